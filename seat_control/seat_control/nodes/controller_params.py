"""The ``lqr_controller``'s parameters as plain values (no rclpy), for the node and the
launcher (which validates a params file with them before anything starts)."""
from __future__ import annotations

from seat_common.interfaces import FRAME_SEAT, QosSpec
from seat_common.paramspec import LIFECYCLE_PARAMS, RT_PARAMS, ParamSpec
from seat_control.controllers import (CONTROLLERS, DEFAULT_SKYHOOK_C, LEVEL_CORNER_HZ,
                                      LEVEL_CORNER_OWN)
from seat_control.level import DEFAULT_LEVEL_CORNER_HZ, MAX_LEVEL_CORNER_HZ
from seat_control.lqr import PAPER_WEIGHTS
from seat_sim.paramspec import PLANT_PARAMS

__all__ = ["CONTROLLER_PARAMS", "DESIGN_KEYS", "DYNAMIC_KEYS", "KALMAN_SUB",
           "PLANT_STATUS_SUB", "plain_value"]

#: With the estimator every sample matters (the filter integrates them): best effort, deep.
KALMAN_SUB = QosSpec("best_effort", "volatile", 50)
#: The plants' statuses on /diagnostics, taken by the watchdog: best effort (a reliable
#: reader would make a plant's last flush wait on a killed controller), a few seconds deep.
PLANT_STATUS_SUB = QosSpec("best_effort", "volatile", 50)

DESIGN_KEYS = ("controller", "y_max", "alpha", "delta", "K", "skyhook_c",
                "level_corner_hz") + tuple(
    s.name for s in PLANT_PARAMS)
#: parameters that may change at run time (the rest are read-only): a design key redesigns
#: the gain, the stroke guard's limit and taper take effect at the next state
DYNAMIC_KEYS = DESIGN_KEYS + ("stroke_limit_m", "stroke_taper")

CONTROLLER_PARAMS = (
    ParamSpec("controller", "lqr", "control law", choices=CONTROLLERS),
    ParamSpec("y_max", list(PAPER_WEIGHTS.y_max),
              "Bryson maxima of seat displacement, velocity, acceleration", "m, m/s, m/s^2",
              length=3),
    ParamSpec("alpha", list(PAPER_WEIGHTS.alpha), "Bryson output weights (eq. 20)", "",
              length=3),
    ParamSpec("delta", PAPER_WEIGHTS.delta, "Bryson command weight (eq. 21)", "", lo=0.0,
              lo_open=True),
    ParamSpec("K", [], "explicit gain (7 values, empty = design from the weights)",
              "per state unit", length=7, allow_empty=True),
    ParamSpec("skyhook_c", DEFAULT_SKYHOOK_C, "sky-hook damping coefficient", "N s/m", lo=0.0),
    ParamSpec("level_corner_hz", LEVEL_CORNER_OWN,
              "corner of the road-level reference: the law acts on heights relative to the "
              "road level tracked from the wheel (-1 = the controller's own: "
              f"{DEFAULT_LEVEL_CORNER_HZ:g} Hz, pid {LEVEL_CORNER_HZ['pid']:g} Hz; 0 = off: "
              "absolute heights; lqr-paper is always on absolute heights)", "Hz",
              lo=LEVEL_CORNER_OWN, hi=MAX_LEVEL_CORNER_HZ),
    ParamSpec("stroke_limit_m", 0.05, "seat end stop |z1 - z2|; the command is limited "
              "near it (0 = off)", "m", lo=0.0, hi=0.5),
    ParamSpec("stroke_taper", 0.8, "fraction of the stroke limit where limiting starts", "",
              lo=0.0, hi=1.0),
    ParamSpec("state_timeout_s", 0.010, "state older than this is stale -> u = 0", "s",
              lo=0.0005, hi=1.0),
    ParamSpec("frame_id", FRAME_SEAT, "frame of the command (and of the states answered)"),
    ParamSpec("estimator", "none",
              "none: feed back the full state of seat/state (as the paper); kalman: feed back "
              "a steady-state Kalman estimate from what a real seat measures (seat and floor "
              "accelerometers, stroke = seat minus body position; docs/estimation.md)",
              choices=("none", "kalman")),
    ParamSpec("kalman_design_speed_kmh", 80.0, "speed the Kalman filter is designed for",
              "km/h", lo=0.0, lo_open=True, hi=300.0),
    ParamSpec("lockstep", False,
              "the plant runs in lockstep (seatstack run --lockstep) and waits for every "
              "answer: subscribe to the plant's samples reliably, so none is lost"),
    ParamSpec("kalman_force_sensor", False,
              "also measure the actuator force F_a (effort[0] of seat/state: the simulator's "
              "F_a, a real seat's load cell or drive current)"),
) + PLANT_PARAMS + RT_PARAMS + LIFECYCLE_PARAMS


def plain_value(value):
    """A parameter value as plain Python (rclpy gives array.array for double arrays)."""
    return list(value) if type(value).__name__ in ("array", "list", "tuple") else value

"""Seat controllers, by name (``--controller``; the table :data:`CONTROLLER_INFO`). The
state-feedback laws ``u = sat(-K x_rel)``:

* ``passive``   : K = 0 (u = 0);
* ``skyhook``   : K = [0, c_sky/ka, 0, 0, 0, 0, 0] (ideal sky-hook damper on the seat mass);
* ``lqr``       : K from Bryson's rule on the actual model (default active controller);
* ``lqg``       : the LQR on measurable outputs (:func:`seat_control.estimation.design_lqg`);
* ``lqr-paper`` : the gain printed in eq. (22), on the absolute state ``x``.

``x_rel`` is the state relative to the tracked road level (:mod:`seat_control.level`), which
makes the law blind to a constant road level and grade; ``lqr-paper`` alone feeds back the
absolute heights, as the paper does, and is not invariant to a road level.

Two laws have an inner computation (objects with ``command(x) -> u`` and ``reset()``,
simulated step by step), on the same ``x_rel``:

* ``mpc`` : the constrained MPC of :mod:`seat_control.mpc` (stroke end stop and saturation);
* ``pid`` : the PID baseline of :mod:`seat_control.pid`.

The laws themselves are in :mod:`.feedback` (the state feedback), :mod:`.mpc`, :mod:`.pid`
and :mod:`.lqr`; this module names them and builds them (:func:`make_controller`).
"""
from __future__ import annotations

import math

import numpy as np

from seat_sim.params import TABLE1, BusSeatParams

from .errors import DesignError
from .feedback import (StateFeedback, check_stabilising, closed_loop_poles, feedback_command,
                       level_feedback, saturate, stroke_guard)
from .level import DEFAULT_LEVEL_CORNER_HZ, LevelReference
from .lqr import PAPER_K, PAPER_WEIGHTS, BrysonWeights, design_lqr

__all__ = [
    "CONTROLLERS", "CONTROLLER_INFO", "STEPWISE_CONTROLLERS", "DEFAULT_CONTROLLER",
    "DEFAULT_SKYHOOK_C",
    "StateFeedback", "ABSOLUTE_CONTROLLERS", "level_for", "default_level_corner_hz",
    "LEVEL_CORNER_HZ", "LEVEL_CORNER_OWN",
    "make_controller", "feedback_command", "level_feedback", "saturate", "stroke_guard",
    "closed_loop_poles", "check_stabilising",
]

#: The one table of the controllers: name (``--controller``, the node's ``controller``
#: parameter, the study's lists) -> what it is, in one line. Every help text and list of
#: controllers is built from it (tests/test_cli_help.py).
CONTROLLER_INFO: dict[str, str] = {
    "lqr": "LQR by Bryson's rule on the model (eqs. 11-21), on heights relative to a "
           "tracked road level (the default; docs/controllers.md)",
    "lqr-paper": "the gain printed in eq. (22), on absolute heights as in the paper "
                 "(not invariant to a road level)",
    "mpc": "constrained MPC: the seat's end stop and the actuator's saturation",
    "pid": "PID on the seat's absolute velocity (sky-hook damper, spring and mass)",
    "skyhook": "ideal sky-hook damper on the seat mass",
    "lqg": "LQR on measurable outputs (stroke, seat velocity, seat acceleration); with "
           "--estimator kalman the LQG (docs/estimation.md)",
    "passive": "no control: u = 0",
}
#: Names accepted by ``--controller``.
CONTROLLERS = tuple(CONTROLLER_INFO)
#: The controllers that are not a plain state feedback (see the module docstring).
STEPWISE_CONTROLLERS = ("mpc", "pid")
#: The controllers that feed back the absolute state (no level reference, whatever asked).
ABSOLUTE_CONTROLLERS = ("lqr-paper", "passive")
DEFAULT_CONTROLLER = "lqr"
#: Default sky-hook damping coefficient [N s/m].
DEFAULT_SKYHOOK_C = 2000.0


#: Each controller's own corner of the road-level reference [Hz], where it is not
#: :data:`~seat_control.level.DEFAULT_LEVEL_CORNER_HZ`. The PID's gains were tuned on
#: absolute heights; at 0.15 Hz its level costs +1.1 % of a_w, at 0.135 Hz +0.9 % while it
#: still lets go of a 10 cm step (docs/controllers.md, "Why 0.15 Hz").
LEVEL_CORNER_HZ = {"pid": 0.135}
#: The ``level_corner_hz`` that asks for the controller's own corner (the node's default).
LEVEL_CORNER_OWN = -1.0


def default_level_corner_hz(name: str) -> float:
    """Controller ``name``'s own level corner [Hz] (0 for the :data:`ABSOLUTE_CONTROLLERS`)."""
    if name in ABSOLUTE_CONTROLLERS:
        return 0.0
    return LEVEL_CORNER_HZ.get(name, DEFAULT_LEVEL_CORNER_HZ)


def level_for(name: str, corner_hz: float | None = None, dt_s: float = 1e-3
              ) -> LevelReference:
    """The level reference of controller ``name``: ``corner_hz`` [Hz] (None or
    :data:`LEVEL_CORNER_OWN` = the controller's own, :func:`default_level_corner_hz`;
    0 = off), always off for the :data:`ABSOLUTE_CONTROLLERS`; ``dt_s`` [s] the loop step."""
    if name in ABSOLUTE_CONTROLLERS:
        return LevelReference(0.0, dt_s)
    if corner_hz is None or corner_hz == LEVEL_CORNER_OWN:
        corner_hz = default_level_corner_hz(name)
    return LevelReference(corner_hz, dt_s)


def make_controller(
    name: str = DEFAULT_CONTROLLER,
    params: BusSeatParams = TABLE1,
    weights: BrysonWeights = PAPER_WEIGHTS,
    K: np.ndarray | None = None,
    skyhook_c: float = DEFAULT_SKYHOOK_C,
    realtime: bool = False,
    level_corner_hz: float | None = None,
    dt_s: float = 1e-3,
):
    """Build a controller by name (see :data:`CONTROLLERS`), or from an explicit gain ``K``.

    A :class:`StateFeedback`, or for ``mpc`` and ``pid`` a law object (``realtime``: the MPC
    falls back to the LQR command when a solve overruns its time budget). Every law but the
    :data:`ABSOLUTE_CONTROLLERS` acts on the state relative to the road level tracked at
    ``level_corner_hz`` (:func:`level_for`); ``dt_s`` [s] is the loop step."""
    if name not in CONTROLLER_INFO:
        raise DesignError(f"unknown controller {name!r}; choose one of: "
                          f"{', '.join(CONTROLLERS)}")
    level = level_for(name, level_corner_hz, dt_s)
    if K is not None:
        if name in STEPWISE_CONTROLLERS:
            raise DesignError(f"an explicit gain K is a state feedback: it cannot be the "
                              f"{name} controller (leave K empty, or choose lqr)")
        Kv = np.asarray(K, dtype=float).reshape(-1)
        if Kv.size != 7:
            raise DesignError(f"gain K must have 7 values (one per state), got {Kv.size}")
        if not np.all(np.isfinite(Kv)):
            raise DesignError(f"gain K must be finite, got {Kv.tolist()}")
        check_stabilising(Kv, params)
        return StateFeedback("lqr-custom" if name == DEFAULT_CONTROLLER else name, Kv.copy(),
                             level=level)
    if name == "passive":
        return StateFeedback(name, np.zeros(7))
    if name == "mpc":
        from .mpc import MpcLaw, design_mpc
        return MpcLaw(design_mpc(params, weights), realtime=realtime, level=level)
    if name == "pid":
        from .pid import make_pid
        return make_pid(params, dt_s=dt_s, level=level)
    if name == "lqr":
        return StateFeedback(name, design_lqr(params, weights).K, level=level)
    if name == "lqr-paper":
        return StateFeedback(name, PAPER_K.copy())
    if name == "lqg":
        from .estimation import design_lqg
        d = design_lqg(params, weights)
        # on the plant state the road term of K_est is dropped: with the level reference the
        # tracked level stands in for the road (K_est sums to 0 over z1, z2, z3, zeta)
        return StateFeedback(name, np.ascontiguousarray(d.K_est[:7]), level=level,
                             K_estimate=np.ascontiguousarray(d.K_est))
    if not (math.isfinite(skyhook_c) and skyhook_c >= 0):
        raise DesignError(f"skyhook_c must be a finite number >= 0 N s/m, got {skyhook_c!r}")
    K = np.zeros(7)
    K[1] = skyhook_c / params.ka
    return StateFeedback(name, K, level=level)

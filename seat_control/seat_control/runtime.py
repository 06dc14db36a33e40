"""The controller's running law, without ROS: design from a configuration, answer a state,
swap in a redesign between two states, and the estimator path.

The controller node (``seat_control.nodes.controller_node``) is an adapter around
:class:`LawRuntime`: it reads the states and the sensor samples off the wire and publishes
what :meth:`LawRuntime.answer` returns. A configuration is a plain dict with the keys of the
node's parameters (``controller``, ``y_max``, ``alpha``, ``delta``, ``K``, ``skyhook_c``,
``level_corner_hz``, ``lockstep``, the plant parameters, ``stroke_limit_m``, ``stroke_taper``,
``estimator``, ``kalman_design_speed_kmh``, ``kalman_force_sensor``).
"""
from __future__ import annotations

import math
import threading
from typing import Callable

import numpy as np

from seat_common.cdr import CdrError, JointStateReader, JointStateView
from seat_sim.paramspec import PLANT_PARAMS
from seat_sim.params import GRAVITY_M_S2, BusSeatParams

from .controllers import StateFeedback, level_feedback, level_for, make_controller
from .lqr import BrysonWeights

__all__ = ["LawRuntime", "Redesigner", "design_law", "check_design", "describe_law",
           "has_memory", "is_stepwise", "gain_of", "OFF_LEVEL", "accel_z", "stroke_sample_m"]

#: The road-level reference that is off (the stepwise laws track their own level).
OFF_LEVEL = make_controller("passive").level


def accel_z(imu) -> float:
    """Vertical acceleration of an ``sensor_msgs/Imu`` sample, gravity removed [m/s^2]."""
    return imu.linear_acceleration.z - GRAVITY_M_S2


def stroke_sample_m(joint_state) -> float:
    """Seat stroke z1 - z2 of a /seat/stroke sample [m] (NaN if malformed)."""
    return joint_state.position[0] if len(joint_state.position) >= 1 else math.nan


def _plant(cfg: dict) -> BusSeatParams:
    return BusSeatParams(**{s.name: cfg[s.name] for s in PLANT_PARAMS})


def design_law(cfg: dict):
    """The control law of ``cfg``; ValueError (naming the input) if it cannot be designed.

    In lockstep the plant waits for every answer, so the MPC solves to the end, as offline;
    in real time a solve over its budget answers with the LQR command."""
    w = BrysonWeights(tuple(cfg["y_max"]), tuple(cfg["alpha"]), cfg["delta"])
    K = cfg["K"] if cfg["K"] else None
    return make_controller(cfg["controller"], _plant(cfg), w, K, cfg["skyhook_c"],
                           realtime=not cfg["lockstep"],
                           level_corner_hz=cfg["level_corner_hz"])


def check_design(cfg: dict) -> None:
    """The cheap part of :func:`design_law` (weights, plant, the length of ``K``), for a
    parameter callback; the Riccati solve runs later, off the loop. ValueError if bad."""
    _plant(cfg)
    BrysonWeights(tuple(cfg["y_max"]), tuple(cfg["alpha"]), cfg["delta"])
    if cfg["K"] and len(cfg["K"]) != 7:
        raise ValueError(f"gain K must have 7 values, got {len(cfg['K'])}")
    level_for(cfg["controller"], cfg["level_corner_hz"])


def is_stepwise(law) -> bool:
    """The MPC and the PID: laws that compute u themselves (``law.command``)."""
    return not isinstance(law, StateFeedback)


def has_memory(law) -> bool:
    """A law whose answer depends on the states before (a PID, a road-level reference):
    every state must reach it, answered or not."""
    return getattr(law, "stateful", False) or law.level.active


def gain_of(law) -> np.ndarray:
    """(7,) gain of a state feedback; of the MPC, its fallback LQR gain; else zeros."""
    return np.ascontiguousarray(getattr(law, "K", np.zeros(7)), dtype=float)


def warm_up(law) -> None:
    """Run a stepwise law's first solves before the loop (DAQP's first call is slow); for a
    state feedback, compile (or load) its kernel."""
    if is_stepwise(law):
        for _ in range(50):
            law.command(np.zeros(7))
        law.reset()
    else:
        level_feedback(law.K, law.level_Af, law.level_Bf, law.level_s.copy(), np.zeros(7),
                       np.zeros(7), 0.05, 0.8)


def describe_law(law) -> str:
    """One line: the law and its gain (the MPC: horizon, stroke margin, fallback gain)."""
    K = gain_of(law)
    if law.name == "mpc":
        st = law.design.settings
        return (f"mpc: horizon {st.horizon} x {st.step_s * 1e3:g} ms, stroke within "
                f"{(law.stroke_limit_m - law.stroke_margin_m) * 1e3:g} mm in the prediction;"
                f" LQR fallback K = {np.array2string(K, precision=4)}")
    if law.name == "pid":
        return f"pid: {law}"
    return f"{law.name}: K = {np.array2string(K, precision=4)}"


class LawRuntime:
    """The law the loop answers with, its stroke guard, and the Kalman path.

    ``running`` is one tuple ``(law, stepwise, K)``: :meth:`install` swaps it in one
    assignment and :meth:`answer` reads it once per state, so a state is answered by the
    old law or the new one, never a mix. ``counters`` (shared with the caller) gets
    ``state_nonfinite`` and ``imu_unmatched``. ``last_u`` is the command the plant holds [-]
    (the Kalman filter predicts with it on a state not answered).
    """

    def __init__(self, cfg: dict, counters: dict) -> None:
        self._lock = threading.Lock()
        self.counters = counters
        self.cfg = cfg
        self.frame_id = cfg["frame_id"]
        self.reader = JointStateReader()
        #: called before each measurement: puts the pending sensor samples into kf_matcher
        self.drain: Callable[[], None] = lambda: None
        self.x = np.zeros(7)                 # the state answered
        self._xs = np.zeros(7)               # a state not answered
        self.u_max_abs = 0.0                 # the largest |u| sent [-]
        law = design_law(cfg)
        warm_up(make_controller("lqr"))       # the state feedback's kernel, whatever the law
        warm_up(law)
        self.law, self.stepwise, self.K = law, is_stepwise(law), gain_of(law)
        self.running = (law, self.stepwise, self.K)
        self._xc = np.zeros(7)               # the state relative to the road level
        self.last_u = 0.0
        self.kf = self.kf_matcher = self.kf_y = None
        self.slots: dict[str, int] = {}
        if cfg["estimator"] == "kalman":
            self._design_kalman(cfg)
        self.set_guard(cfg["stroke_limit_m"], cfg["stroke_taper"])

    # ------------------------------------------------------------------ design
    def _design_kalman(self, cfg: dict) -> None:
        from .estimation import design_kalman, seat_kit
        from .kalman import MeasurementMatcher, SteadyStateKalman
        try:
            kd = design_kalman(_plant(cfg), seat_kit(cfg["kalman_force_sensor"]),
                               speed_kmh=cfg["kalman_design_speed_kmh"], dt_s=1e-3)
            kf = SteadyStateKalman(kd, self.K if self.stepwise else self.law,
                                   stroke_limit_m=cfg["stroke_limit_m"],
                                   stroke_taper=cfg["stroke_taper"],
                                   level=OFF_LEVEL if self.stepwise else self.law.level)
        except ValueError as exc:
            raise ValueError(f"estimator: {exc}") from None
        kf.warm_up()                          # compile / load the kernels now
        self.slots = {name: i for i, name in enumerate(kd.sensors.sensors)}
        self.kf_matcher = MeasurementMatcher(kd.n_outputs)
        self.kf_y = np.zeros(kd.n_outputs)
        self.kf = kf

    def describe_kalman(self) -> str:
        kd = self.kf.design
        return (f"estimator: steady-state Kalman filter, {kd.n_states} states, sensors "
                f"{', '.join(kd.sensors.sensors)}")

    def install(self, cfg: dict, law) -> None:
        """Make ``law`` (designed from ``cfg``) the running one, on the full-state and the
        estimator path at once; ValueError (nothing changed) if the filter refuses it. The
        road level tracked so far carries over."""
        warm_up(law)
        stepwise, K = is_stepwise(law), gain_of(law)
        old = self.running[0]
        if old.level.active and law.level.active:
            law.level_s[:] = old.level_s
        with self._lock:
            if stepwise:                      # the guard as it is now (see set_guard)
                law.stroke_limit_m, law.stroke_taper = self.stroke_limit_m, self.stroke_taper
            if self.kf is not None:
                self.kf.set_gain(law)         # validates first, then one reference assignment
                self.kf.set_level(law.level if not stepwise else OFF_LEVEL)
            self.cfg, self.law, self.stepwise, self.K = cfg, law, stepwise, K
            self.running = (law, stepwise, K)

    def set_guard(self, stroke_limit_m: float, stroke_taper: float) -> None:
        """The stroke guard [m, -] on the command, the same on the estimate's."""
        with self._lock:                      # not while a redesign installs its law
            self.stroke_limit_m, self.stroke_taper = float(stroke_limit_m), float(stroke_taper)
            if self.stepwise:
                self.law.stroke_limit_m, self.law.stroke_taper = (self.stroke_limit_m,
                                                                  self.stroke_taper)
        if self.kf is not None:
            self.kf.stroke_limit_m = self.stroke_limit_m
            self.kf.stroke_taper = self.stroke_taper

    def update_guard(self, values: dict) -> None:
        """:meth:`set_guard` with ``stroke_limit_m`` and ``stroke_taper`` from ``values``,
        where given (the rest stay)."""
        if "stroke_limit_m" in values or "stroke_taper" in values:
            self.set_guard(float(values.get("stroke_limit_m", self.stroke_limit_m)),
                           float(values.get("stroke_taper", self.stroke_taper)))

    def reset(self) -> None:
        """A new drive: a PID, the road level start again from rest."""
        self.running[0].reset()

    # ------------------------------------------------------------------ the loop's path
    def measure(self, t_ns: int, stroke_m: float, force_n: float) -> bool:
        """Fill ``kf_y`` for the state of stamp ``t_ns`` [ns]: the sensor samples put into
        ``kf_matcher`` (by stamp), the stroke z1 - z2 [m] of the state (NaN: the stroke
        sensor's sample is used) and, with a force sensor, the actuator force [N]. False if
        there is no measurement yet (no filter step then)."""
        put = self.kf_matcher.put
        put(self.slots["stroke"], t_ns, stroke_m)          # NaN: ignored
        if "force" in self.slots:
            if not math.isfinite(force_n):
                return False
            put(self.slots["force"], t_ns, force_n)
        held = self.kf_matcher.take(t_ns, self.kf_y)
        if held > 0:
            self.counters["imu_unmatched"] += held
        return held >= 0

    def answer(self, x: np.ndarray, t_ns: int, stroke_m: float) -> tuple[float, bool]:
        """``(u, fallback)`` for state ``x`` (7,) of stamp ``t_ns``: u in [-1, 1], fallback
        True when the MPC answered with the LQR command. A non-finite full state is
        answered with u = 0 (fail-passive). Sets ``last_u``."""
        law, stepwise, K = self.running       # once: a redesign may swap it meanwhile
        fallback = False
        if self.kf is not None:
            if not self.measure(t_ns, stroke_m, x[6]):
                u = 0.0
            elif not stepwise:
                u = self.kf.step(self.kf_y)
            else:
                xf = self.kf.update(self.kf_y)
                u = law.command(xf[:7])
                self.kf.predict(u)
                fallback = getattr(law, "last_fallback", False)
        elif not math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + x[6]):
            self.counters["state_nonfinite"] += 1
            u = 0.0
        elif stepwise:
            u = law.command(x)
            fallback = getattr(law, "last_fallback", False)
        else:
            u = level_feedback(K, law.level_Af, law.level_Bf, law.level_s, x, self._xc,
                               self.stroke_limit_m, self.stroke_taper)
        self.last_u = u
        return u, fallback

    def skip(self, x: np.ndarray, t_ns: int, stroke_m: float) -> None:
        """A state not answered (the loop fell behind): the filter updates and predicts
        with the command the plant held; a law with memory observes it (its u unused)."""
        if self.kf is None:
            self.running[0].observe(x)
            return
        if not self.measure(t_ns, stroke_m, x[6]):
            return
        law, stepwise, _K = self.running
        if stepwise:
            xf = self.kf.update(self.kf_y)
            law.observe(xf[:7])
            self.kf.predict(self.last_u)
        else:
            self.kf.skip(self.kf_y, self.last_u)

    # ------------------------------------------------------------------ states on the wire
    def read(self, data: bytes) -> JointStateView | None:
        """The state in ``data`` (CDR), or None if it is not a JointState."""
        try:
            return self.reader.read(data)
        except CdrError:
            return None

    def usable(self, msg: JointStateView) -> bool:
        """Three joints with position, velocity and effort, in this seat's frame."""
        return (len(msg.position) == 3 and len(msg.velocity) == 3 and len(msg.effort) >= 1
                and msg.frame_id == self.frame_id)

    def newest(self, take: Callable, active: bool) -> JointStateView | None:
        """Take every pending state (``take()`` gives ``(cdr_bytes, info)`` or None) and
        return the newest to answer, or None. The ones before it are not answered: the
        filter and a law with memory still see them (:meth:`skip_state`). Inactive: all are
        taken (so that none waits) and none is answered."""
        c = self.counters
        memory = active and (self.kf is not None or has_memory(self.running[0]))
        latest, n = None, 0
        while (r := take()) is not None:
            if latest is not None and memory:
                s = self.read(latest)
                if s is not None and self.usable(s):
                    self.skip_state(s)
            latest, n = r[0], n + 1
        if latest is None:
            return None
        if not active:
            c["states_inactive"] += n
            return None
        c["states_skipped"] += n - 1       # only the newest state is worth answering
        s = self.read(latest)
        if s is None:
            c["states"] += 1
            c["state_malformed"] += 1
        return s

    def measure_state(self, msg: JointStateView) -> bool:
        """:meth:`measure` for state ``msg``, after :attr:`drain`."""
        self.drain()
        return self.measure(msg.sec * 1_000_000_000 + msg.nanosec,
                            msg.position[0] - msg.position[1], msg.effort[0])

    def answer_state(self, msg: JointStateView) -> tuple[float, bool] | None:
        """``(u, fallback)`` for state ``msg`` (:meth:`answer`), or None if it is malformed
        or of another frame (counted, not answered)."""
        c = self.counters
        c["states"] += 1
        p, v, e = msg.position, msg.velocity, msg.effort
        if len(p) != 3 or len(v) != 3 or len(e) < 1:
            c["state_malformed"] += 1
            return None
        if msg.frame_id != self.frame_id:
            c["state_frame"] += 1
            return None
        x = self.x
        x[0], x[1], x[2], x[3], x[4], x[5], x[6] = p[0], v[0], p[1], v[1], p[2], v[2], e[0]
        if self.kf is not None:
            self.drain()
        u, fallback = self.answer(x, msg.sec * 1_000_000_000 + msg.nanosec, p[0] - p[1])
        c["commands"] += 1
        if u == 1.0 or u == -1.0:
            c["saturated"] += 1
        au = -u if u < 0 else u
        if au > self.u_max_abs:
            self.u_max_abs = au
        return u, fallback

    def skip_state(self, msg: JointStateView) -> None:
        """:meth:`skip` for a usable state ``msg``."""
        p, v, e, x = msg.position, msg.velocity, msg.effort, self._xs
        x[0], x[1], x[2], x[3], x[4], x[5], x[6] = p[0], v[0], p[1], v[1], p[2], v[2], e[0]
        if self.kf is not None:
            self.drain()
        self.skip(x, msg.sec * 1_000_000_000 + msg.nanosec, p[0] - p[1])

    def status_values(self) -> dict:
        """What the node reports on /diagnostics about the law (the MPC: its solves)."""
        law = self.law
        values = dict(controller=law.name, u_max_abs=self.u_max_abs,
                      K=" ".join(f"{k:.6g}" for k in self.K))
        if law.name == "mpc":     # its solves; a fallback answered with the LQR command
            p50, p99 = law.solve_percentiles_s()
            values.update(mpc_solves=law.solves, mpc_fallbacks=law.fallbacks,
                          mpc_stroke_active=law.stroke_active,
                          mpc_solve_p50_ms=round(p50 * 1e3, 4),
                          mpc_solve_p99_ms=round(p99 * 1e3, 4),
                          mpc_solve_max_ms=round(law.solve_s_max * 1e3, 4))
        return values


class Redesigner:
    """One worker thread that designs the newest posted configuration: a burst of changes
    ends with the design of the last one, whatever the solve times. ``apply(cfg)`` runs on
    the worker for each configuration taken."""

    def __init__(self, apply: Callable[[dict], None]) -> None:
        self._apply = apply
        self._lock = threading.Lock()
        self._request: dict | None = None
        self._wake = threading.Event()
        self._running = True
        self._thread = threading.Thread(target=self._work, name="redesign", daemon=True)
        self._thread.start()

    def post(self, cfg: dict) -> None:
        with self._lock:
            self._request = cfg
        self._wake.set()

    def stop(self) -> None:
        self._running = False
        self._wake.set()

    def _work(self) -> None:
        while True:
            self._wake.wait()
            if not self._running:
                return
            with self._lock:
                cfg, self._request = self._request, None
                self._wake.clear()
            if cfg is not None:
                self._apply(cfg)

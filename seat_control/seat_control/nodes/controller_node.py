"""``lqr_controller`` node: u = sat(-K x) at 1 kHz, driven by each /seat/state sample on a
dedicated loop thread that waits on the state subscription (no executor on the 1 kHz path).

The command's stamp is the stamp of the state it was computed from, so latency can be read
from any log. Gains are designed at start-up from the ROS parameters (Bryson weights and
plant parameters, as in the paper), or taken from ``K`` or the ``lqr-paper`` preset.
Changing a weight at runtime redesigns K on a worker thread and swaps it in atomically
between two cycles. A stale state (no sample for ``state_timeout_s``) or a non-finite one
makes the node output u = 0 and report ERROR on /diagnostics, unless the plant's own last
status there says that its drive has ended: then the silence is the end of the drive, logged
and reported at INFO (level OK, "drive ended: ...").
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState

from seat_control.controllers import (CONTROLLERS, DEFAULT_SKYHOOK_C, StateFeedback,
                                      level_feedback, make_controller)
from seat_control.level import DEFAULT_LEVEL_CORNER_HZ, MAX_LEVEL_CORNER_HZ
from seat_control.lqr import PAPER_WEIGHTS, BrysonWeights
from seat_common.lifecycle import LIFECYCLE_PARAMS, ManagedNode
from seat_common.loop import freeze_gc
from seat_common.cdr import CdrError, JointStateReader, JointStateView
from seat_common.messages import vector_template
from seat_common.interfaces import (CMD_FALLBACK_LQR, CMD_NOTICE_PASSIVE, CONTROL_PUB,
                                    CONTROL_SUB, FRAME_SEAT, TOPICS, QosSpec)
from seat_common.node import (ERROR, OK, WARN, Diagnostics, StartupError,
                                   apply_rt_params, declare_params, flush_publishers,
                                   qos_profile, run_node)
from seat_common.polling import PolledSubscription, SubscriptionWaiter
from seat_sim.params import GRAVITY_M_S2, BusSeatParams
from seat_common.paramspec import RT_PARAMS, ParamSpec
from seat_sim.paramspec import PLANT_PARAMS

__all__ = ["ControllerNode", "CONTROLLER_PARAMS", "main"]

#: With the estimator every sample matters (the filter integrates them): best effort, deep.
KALMAN_SUB = QosSpec("best_effort", "volatile", 50)
#: The plants' statuses on /diagnostics, taken by the watchdog: best effort (a reliable
#: reader would make a plant's last flush wait on a killed controller), a few seconds deep.
PLANT_STATUS_SUB = QosSpec("best_effort", "volatile", 50)
#: The plant nodes (the simulator, the hardware driver) whose status says the drive ended.
PLANT_NODES = ("seat_sim", "seat_driver")
#: How long a stale state waits for the plant's word before it is an ERROR [s]: a plant
#: sends its last status right after its last state (the driver after flushing its samples);
#: a plant that stops mid-drive sends none, and a state that comes again decides at once.
END_OF_DRIVE_WAIT_S = 2.0

_DESIGN_KEYS = ("controller", "y_max", "alpha", "delta", "K", "skyhook_c",
                "level_corner_hz") + tuple(
    s.name for s in PLANT_PARAMS)
#: parameters that may change at run time (the rest are read-only): a design key redesigns
#: the gain, the stroke guard's limit and taper take effect at the next state
_DYNAMIC_KEYS = _DESIGN_KEYS + ("stroke_limit_m", "stroke_taper")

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
    ParamSpec("level_corner_hz", DEFAULT_LEVEL_CORNER_HZ,
              "corner of the road-level reference: the law acts on heights relative to the "
              "road level tracked from the wheel (0 = off: absolute heights; lqr-paper is "
              "always on absolute heights)", "Hz", lo=0.0, hi=MAX_LEVEL_CORNER_HZ),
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


def _plain(value):
    """A parameter value as plain Python (rclpy gives array.array for double arrays)."""
    return list(value) if type(value).__name__ in ("array", "list", "tuple") else value


def _accel_z(msg) -> float:
    """Vertical acceleration of an Imu sample with gravity removed [m/s^2]."""
    return msg.linear_acceleration.z - GRAVITY_M_S2


def _stroke_m(msg) -> float:
    """Seat stroke z1 - z2 of a /seat/stroke sample [m] (NaN if malformed)."""
    return msg.position[0] if len(msg.position) >= 1 else math.nan


class ControllerNode(ManagedNode):
    """The controller as a managed node: ``configure`` designs the gain from the current
    parameters (refused, with the reason logged, if the design fails: an explicit ``K`` that
    does not stabilise the seat, for instance); ``activate`` starts answering the states;
    ``deactivate`` stops answering and sends the plant a fail-passive notice (u = 0)."""

    def __init__(self) -> None:
        super().__init__("lqr_controller")
        self._lock = threading.Lock()           # the running law, its guard, the redesign
        self.cfg = declare_params(self, CONTROLLER_PARAMS, dynamic=_DYNAMIC_KEYS)
        # the process part of the real-time settings (mlockall takes most of a second) before
        # the endpoints exist: the plant starts stepping once it sees them
        self._rt_applied = apply_rt_params(self, self.cfg, thread=False)
        self.law = self._design(self.cfg)      # raises StartupError on a bad design input
        # the MPC and the PID compute u themselves (``stepwise``); the others are a gain K
        self.stepwise = _stepwise(self.law)
        self.K = _gain(self.law)
        # what the loop thread uses, as one tuple (law, stepwise, K): a redesign swaps it in
        # one assignment, and the loop reads it once per state, so it never mixes two laws
        self.running = (self.law, self.stepwise, self.K)
        self._xc = np.zeros(7)                  # the state relative to the road level
        _state_feedback_warm_up()               # compile / load the kernels before the loop
        _warm_up(self.law)
        # estimator: kalman -- the filter (SteadyStateKalman), the matcher that assembles its
        # measurement y from the sensor topics by stamp, and those topics' subscriptions
        self.kf = None
        if self.cfg["estimator"] == "kalman":
            self._design_kalman(self.cfg)
        self._set_guard(self.cfg["stroke_limit_m"], self.cfg["stroke_taper"])
        # 1 s of commands kept for reliable readers that fall behind (the recorder): with
        # depth 10 a recorder stalled for 10 ms lost commands for good. The plant reads best
        # effort depth 1, so this does not queue anything on the control path.
        q = qos_profile(CONTROL_PUB)
        q.depth = 1000
        self.pub = self.create_publisher(Vector3Stamped, TOPICS.command, q)
        self.diag = Diagnostics(self)
        # the loop thread waits on the state subscription itself (see seat_sim polling.py):
        # one wake-up per state, no executor dispatch on the 1 kHz path
        # raw bytes, read by JointStateReader: no message object per state
        self.state_sub = PolledSubscription(self, JointState, TOPICS.state,
                                            qos_profile(self._sample_qos()), raw=True)
        self.state_reader = JointStateReader()
        self.frame_id = self.cfg["frame_id"]
        self.cmd_cdr = vector_template(self.frame_id)   # the 1 kHz answer, as CDR
        # the last state answered (its stamp) and the command sent for it [-]: plain
        # attributes, not a message object, on the 1 kHz path
        self.last_sec = self.last_nanosec = 0
        self.last_u = 0.0
        self.x = np.zeros(7)
        self.last_state_mono = 0.0
        self.stale = False
        self.counters = dict(states=0, commands=0, state_nonfinite=0, state_malformed=0,
                             state_frame=0, stale_events=0, saturated=0, redesigns=0,
                             redesign_failures=0, states_skipped=0, wakeups=0,
                             imu_unmatched=0, states_inactive=0)
        self.active = False             # lifecycle: answer states only while active
        self.last_stamp_ns = -1
        self.u_max_abs = 0.0
        # one redesign worker; a parameter change only posts the newest configuration, so a
        # burst of changes ends with the design of the last one, whatever the solve times
        self._design_request: dict | None = None
        self._design_wake = threading.Event()
        self._designer = threading.Thread(target=self._redesign_worker, name="redesign",
                                          daemon=True)
        self._designer.start()
        self.add_on_set_parameters_callback(self._on_params)
        # the plant's statuses, polled by the watchdog and the status timer (no executor):
        # its last one says whether the silence after its last state is the end of the drive
        self.plant_status = PolledSubscription(self, DiagnosticArray, "/diagnostics",
                                               qos_profile(PLANT_STATUS_SUB))
        ns = self.get_namespace().rstrip("/")
        self._plant_ids = {f"{ns}/{n}" for n in PLANT_NODES}
        self.drive_ended: str | None = None     # "drive ended: ..." while the plant says so
        self._stale_report = None    # (monotonic s, age s, counters) awaiting the plant's word
        self._status_lock = threading.Lock()
        self.create_timer(1.0, self._publish_diagnostics)
        self._running = True
        self._loop_ready = threading.Event()   # set by the loop thread, ready to answer
        self._thread = threading.Thread(target=self._loop, name="controller_loop", daemon=True)
        self.get_logger().info(f"controller {_describe(self.law, self.K)}")

    def _sample_qos(self) -> QosSpec:
        """QoS of the sample subscriptions: with the estimator every sample matters (deep);
        in lockstep none may be lost (reliable)."""
        # a law with memory (the filter, a PID, the road level) wants every sample too
        deep = self.cfg["estimator"] == "kalman" or _has_memory(self.running[0])
        base = KALMAN_SUB if deep else CONTROL_SUB
        if self.cfg["lockstep"]:
            return QosSpec("reliable", base.durability, base.depth)
        return base

    def on_spin_start(self) -> None:
        self.autostart()

    # -------------------------------------------------------------- lifecycle
    def configure_node(self) -> None:
        """Design from the parameters as they are now (a change made while unconfigured
        counts); the running gain changes only if the design succeeds."""
        from rclpy.exceptions import ParameterUninitializedException
        cfg = dict(self.cfg)
        for name in _DYNAMIC_KEYS:
            try:
                cfg[name] = _plain(self.get_parameter(name).value)
            except ParameterUninitializedException:   # declared without a value (K = [])
                continue
        # a ValueError (StartupError is one) refuses the transition, with its reason logged
        self._install(cfg, self._design(cfg))
        self._set_guard(cfg["stroke_limit_m"], cfg["stroke_taper"])
        self._start_loop()
        self.get_logger().info(f"configured {_describe(self.law, self.K)}")

    def _start_loop(self) -> None:
        """Start the loop thread now, not at activation: its real-time settings, the gc
        freeze and the first pass of its wait set cost tens of ms, which the first states of
        a drive must not wait for. It answers nothing until the node is active."""
        if not self._thread.is_alive():
            self._thread.start()
        if not self._loop_ready.wait(10.0):
            self.get_logger().warning("the loop thread took over 10 s to start")

    def _stateful(self) -> bool:
        return _has_memory(self.running[0])

    def activate_node(self) -> None:
        self.last_state_mono = 0.0      # no watchdog until the first state after activation
        self.stale = False
        law, stepwise, _K = self.running
        law.reset()                     # a PID, the road level start again from rest
        self.active = True
        if not self._thread.is_alive():
            self._thread.start()

    def deactivate_node(self) -> None:
        self.active = False
        if self.last_state_mono:        # tell the plant: u = 0 from now on
            self.pub.publish(self.cmd_cdr.encode(self.last_sec, self.last_nanosec,
                                                 CMD_NOTICE_PASSIVE, 0.0, 0.0))
            self.last_u = 0.0

    def on_exit(self) -> None:
        self._running = False
        self._design_wake.set()           # ends the redesign worker
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self.state_sub.destroy()
        try:
            self._stale_verdict(final=True)   # a stale state still waiting: decided now
        except Exception:                      # noqa: BLE001  (the context may be gone)
            pass
        self.plant_status.destroy()
        # the last commands (and statuses) reach the recorder
        flush_publishers([self.pub, self.diag.publisher], timeout_s=5.0)

    def _loop(self) -> None:
        applied = self._rt_applied + apply_rt_params(self, self.cfg, threading.get_native_id(),
                                                     process=False)
        if applied:
            self.get_logger().info("real-time settings: " + ", ".join(applied))
        if self.cfg["freeze_gc"]:
            freeze_gc()
        waiter = SubscriptionWaiter(self, [self.state_sub])
        waiter.wait(0.0)                 # the wait set's first pass, before any state
        take = self.state_sub.take
        timeout_s = self.cfg["state_timeout_s"]
        c = self.counters
        self._loop_ready.set()
        while self._running and self.context.ok():
            c["wakeups"] += 1
            if not waiter.wait(timeout_s):
                if self.active:
                    self._watchdog()
                continue
            active = self.active
            latest, n = None, 0
            while True:
                r = take()
                if r is None:
                    break
                if latest is not None and active and (self.kf is not None
                                                      or self._stateful()):
                    s = self._read(latest)
                    if s is not None and self._usable(s):
                        self._skip(s)           # the filter (and a PID) see every sample
                latest, n = r[0], n + 1
            if latest is None:
                continue
            if not active:
                c["states_inactive"] += n      # taken so that no stale state waits
                continue
            if n > 1:
                c["states_skipped"] += n - 1   # only the newest state is worth answering
            s = self._read(latest)
            if s is None:
                c["states"] += 1
                c["state_malformed"] += 1
                continue
            self._on_state(s)

    def _read(self, data: bytes) -> JointStateView | None:
        """The state in ``data`` (CDR), or None if it is not a JointState."""
        try:
            return self.state_reader.read(data)
        except CdrError:
            return None

    # -------------------------------------------------------------- design
    def _design_kalman(self, cfg: dict) -> None:
        """The Kalman filter on the measurable signals (``self.kf``), its measurement buffer
        ``self.kf_y``, the matcher of the sensor samples by stamp (``self.kf_matcher``) and the
        sensor subscriptions it is fed from (``self.kf_sources``: subscription, slot of y,
        reading), polled per state."""
        from sensor_msgs.msg import Imu

        from seat_control.estimation import design_kalman, seat_kit
        from seat_control.kalman import MeasurementMatcher, SteadyStateKalman
        try:
            plant = BusSeatParams(**{s.name: cfg[s.name] for s in PLANT_PARAMS})
            kd = design_kalman(plant, seat_kit(cfg["kalman_force_sensor"]),
                               speed_kmh=cfg["kalman_design_speed_kmh"], dt_s=1e-3)
            stepwise = _stepwise(self.law)
            kf = SteadyStateKalman(kd, _gain(self.law) if stepwise else self.law,
                                   stroke_limit_m=cfg["stroke_limit_m"],
                                   stroke_taper=cfg["stroke_taper"],
                                   level=_OFF if stepwise else self.law.level)
        except ValueError as exc:
            raise StartupError(f"lqr_controller: estimator: {exc}") from None
        kf.warm_up()                        # compile / load the kernels now
        slot = kd.sensors.sensors.index
        qos = qos_profile(self._sample_qos())
        self.kf_sources = (
            (PolledSubscription(self, Imu, TOPICS.imu, qos), slot("seat_accel"), _accel_z),
            (PolledSubscription(self, Imu, TOPICS.floor_imu, qos), slot("floor_accel"),
             _accel_z),
            # a real seat's driver: no absolute positions in /seat/state, a stroke sensor
            (PolledSubscription(self, JointState, TOPICS.stroke, qos), slot("stroke"),
             _stroke_m),
        )
        self._kf_stroke = slot("stroke")
        self._kf_force = slot("force") if "force" in kd.sensors.sensors else None
        self.kf_matcher = MeasurementMatcher(kd.n_outputs)
        self.kf_y = np.zeros(kd.n_outputs)
        self.kf = kf
        self.get_logger().info(f"estimator: steady-state Kalman filter, {kd.n_states} states"
                               f", sensors {', '.join(kd.sensors.sensors)}")

    def _kalman_measure(self, msg: JointStateView) -> bool:
        """Fill ``kf_y`` = [seat accel, stroke, floor accel(, force)] for state ``msg``;
        False if there is no measurement (no filter step then).

        The accelerometer samples are matched to the state by stamp (the plant publishes
        them first, with the same stamp); a missing one is replaced by the newest sample of
        that sensor (counted in ``imu_unmatched``), and before the first one there is no
        measurement. The stroke is z1 - z2 from the state (simulator, emulator) or, when the
        state carries no positions (a real seat), the stroke sensor's /seat/stroke sample of
        that stamp. The force, with ``kalman_force_sensor``, is the state's effort[0].
        """
        put = self.kf_matcher.put
        for sub, slot, read in self.kf_sources:
            while True:
                r = sub.take()
                if r is None:
                    break
                st = r[0].header.stamp
                put(slot, st.sec * 1_000_000_000 + st.nanosec, read(r[0]))
        t = msg.sec * 1_000_000_000 + msg.nanosec
        put(self._kf_stroke, t, msg.position[0] - msg.position[1])   # NaN: ignored
        if self._kf_force is not None:
            f = msg.effort[0]                               # actuator force F_a [N]
            if not math.isfinite(f):
                return False
            put(self._kf_force, t, f)
        held = self.kf_matcher.take(t, self.kf_y)
        if held > 0:
            self.counters["imu_unmatched"] += held
        return held >= 0

    def _kalman_skip(self, msg: JointStateView) -> None:
        """A state not answered (the loop fell behind): update (the gain laws' road level
        steps too; a stepwise law steps on the estimate, its u unused) and predict with the
        command the plant actually held."""
        if not self._kalman_measure(msg):
            return
        law, stepwise, _K = self.running
        if stepwise:
            xf = self.kf.update(self.kf_y)
            law.observe(xf[:7])
            self.kf.predict(self.last_u)
        else:
            self.kf.skip(self.kf_y, self.last_u)

    def _skip(self, msg: JointStateView) -> None:
        """A state not answered: the filter sees it (``_kalman_skip``); a law with memory
        observes it (``observe``: the PID steps, its u unused; the road level steps)."""
        if self.kf is not None:
            self._kalman_skip(msg)
            return
        p, v, e = msg.position, msg.velocity, msg.effort
        self.running[0].observe(np.array([p[0], v[0], p[1], v[1], p[2], v[2], e[0]]))

    def _kalman_command(self, msg: JointStateView, law=None, stepwise: bool | None = None
                        ) -> float:
        """u from the Kalman estimate of state ``msg`` (the MPC and the PID: on the estimate
        of the 7 plant states, then the filter predicts with that u). ``law, stepwise``: the
        running law as the caller read it (default: as it is now)."""
        if law is None:
            law, stepwise, _K = self.running
        if not self._kalman_measure(msg):
            return 0.0
        if not stepwise:
            return self.kf.step(self.kf_y)
        xf = self.kf.update(self.kf_y)
        u = law.command(xf[:7])
        self.kf.predict(u)
        return u

    @staticmethod
    def _design(cfg: dict):
        try:
            plant = BusSeatParams(**{s.name: cfg[s.name] for s in PLANT_PARAMS})
            w = BrysonWeights(tuple(cfg["y_max"]), tuple(cfg["alpha"]), cfg["delta"])
            K = cfg["K"] if cfg["K"] else None
            # in lockstep the plant waits for every answer: the MPC solves to the end, as
            # offline; in real time a solve over its budget answers with the LQR command
            return make_controller(cfg["controller"], plant, w, K, cfg["skyhook_c"],
                                   realtime=not cfg["lockstep"],
                                   level_corner_hz=cfg["level_corner_hz"])
        except ValueError as exc:
            raise StartupError(f"lqr_controller: {exc}") from None

    def _on_params(self, params):
        from rcl_interfaces.msg import SetParametersResult
        # rclpy calls this before declare_params' range check (the last callback added runs
        # first): validate here too, then act
        from seat_common.node import reject_invalid
        ok = reject_invalid(self, CONTROLLER_PARAMS, params)
        if not ok.successful:
            return ok
        guard = {p.name: float(p.value) for p in params
                 if p.name in ("stroke_limit_m", "stroke_taper")}
        if guard:
            self._set_guard(guard.get("stroke_limit_m", self.stroke_limit_m),
                            guard.get("stroke_taper", self.stroke_taper))
        changes = {p.name: _plain(p.value) for p in params if p.name in _DESIGN_KEYS}
        if not changes:
            return SetParametersResult(successful=True)
        cfg = dict(self.cfg)
        cfg.update(changes)
        try:
            self._design_check(cfg)
        except StartupError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._design_request = cfg
        self._design_wake.set()
        return SetParametersResult(successful=True)

    def _redesign_worker(self) -> None:
        while True:
            self._design_wake.wait()
            if not self._running:
                return
            with self._lock:
                cfg, self._design_request = self._design_request, None
                self._design_wake.clear()
            if cfg is not None:
                self._redesign(cfg)

    def _design_check(self, cfg):
        # cheap validation in the callback (weights and plant); the ARE solve runs off-thread
        try:
            BusSeatParams(**{s.name: cfg[s.name] for s in PLANT_PARAMS})
            BrysonWeights(tuple(cfg["y_max"]), tuple(cfg["alpha"]), cfg["delta"])
            if cfg["K"] and len(cfg["K"]) != 7:
                raise ValueError(f"gain K must have 7 values, got {len(cfg['K'])}")
        except ValueError as exc:
            raise StartupError(f"lqr_controller: {exc}") from None

    def _redesign(self, cfg):
        try:
            law = self._design(cfg)            # StartupError (a ValueError)
            self._install(cfg, law)            # ValueError: the filter refuses the gain
        except ValueError as exc:
            self.counters["redesign_failures"] += 1
            self.get_logger().error(f"redesign refused, keeping the old gain: {exc}")
            return
        self.counters["redesigns"] += 1
        self.get_logger().info(f"redesigned {_describe(law, self.K)}")

    def _install(self, cfg: dict, law) -> None:
        """Make ``law``'s gain (designed from ``cfg``) the running one, on the full-state and
        the estimator path at once; ValueError (nothing changed) if the filter refuses it."""
        K = _gain(law)
        _warm_up(law)
        stepwise = _stepwise(law)
        old = self.running[0] if hasattr(self, "running") else None
        if old is not None and old.level.active and law.level.active:
            law.level_s[:] = old.level_s    # the road level tracked so far carries over
        with self._lock:
            if stepwise:                    # the guard as it is now (see _set_guard)
                law.stroke_limit_m, law.stroke_taper = self.stroke_limit_m, self.stroke_taper
            if self.kf is not None:
                self.kf.set_gain(law)       # validates first, then one reference assignment
                self.kf.set_level(law.level if not stepwise else _OFF)
            self.cfg, self.law, self.stepwise, self.K = cfg, law, stepwise, K
            self.running = (law, stepwise, K)   # one reference assignment: old or new law

    def _set_guard(self, stroke_limit_m: float, stroke_taper: float) -> None:
        """The stroke guard [m, -] on the command, the same on the estimate's."""
        with self._lock:                    # not while a redesign installs its law
            self.stroke_limit_m, self.stroke_taper = float(stroke_limit_m), float(stroke_taper)
            if _stepwise(self.law):
                self.law.stroke_limit_m, self.law.stroke_taper = (self.stroke_limit_m,
                                                                  self.stroke_taper)
        if self.kf is not None:
            self.kf.stroke_limit_m = self.stroke_limit_m
            self.kf.stroke_taper = self.stroke_taper

    # -------------------------------------------------------------- control
    def _usable(self, msg: JointStateView) -> bool:
        """Three joints with position, velocity and effort, in this seat's frame."""
        return (len(msg.position) == 3 and len(msg.velocity) == 3 and len(msg.effort) >= 1
                and msg.frame_id == self.frame_id)

    def _on_state(self, msg: JointStateView) -> None:
        c = self.counters
        c["states"] += 1
        p, v, e = msg.position, msg.velocity, msg.effort
        if len(p) != 3 or len(v) != 3 or len(e) < 1:
            c["state_malformed"] += 1
            return
        if msg.frame_id != self.frame_id:
            c["state_frame"] += 1        # not this seat's state: not answered
            return
        x = self.x
        x[0], x[1], x[2], x[3], x[4], x[5], x[6] = p[0], v[0], p[1], v[1], p[2], v[2], e[0]
        self.last_sec, self.last_nanosec = msg.sec, msg.nanosec
        law, stepwise, K = self.running       # once: a redesign may swap it meanwhile
        fallback = False
        if self.kf is not None:
            u = self._kalman_command(msg, law, stepwise)
            fallback = stepwise and getattr(law, "last_fallback", False)
        elif not (math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + x[6])):
            c["state_nonfinite"] += 1
            u = 0.0                      # fail-passive on a non-finite state
        elif stepwise:
            u = law.command(x)
            fallback = getattr(law, "last_fallback", False)
        else:
            u = level_feedback(K, law.level_Af, law.level_Bf, law.level_s, x, self._xc,
                               self.stroke_limit_m, self.stroke_taper)
        self.last_u = u
        # vector.y: CMD_FALLBACK_LQR when the MPC answered with the LQR command
        y = CMD_FALLBACK_LQR if fallback else 0.0
        self.pub.publish(self.cmd_cdr.encode(msg.sec, msg.nanosec, 0.0, y, u))
        c["commands"] += 1
        if u == 1.0 or u == -1.0:
            c["saturated"] += 1
        au = -u if u < 0 else u
        if au > self.u_max_abs:
            self.u_max_abs = au
        self.last_state_mono = time.monotonic()
        if self.stale:
            self.stale = False
            self.get_logger().info("state input resumed")

    def _watchdog(self) -> None:
        # lockstep: the plant pauses on the wall clock whenever it waits (for the road, for
        # its readers); a wall-clock silence is no fault there, and the u = 0 sent here,
        # stamped with the last state, would replace the real answer in the plant's queue
        if self.last_state_mono == 0.0 or self.cfg["lockstep"]:
            return
        if self.stale:
            self._stale_verdict()        # the plant's word may have come meanwhile
            return
        now = time.monotonic()
        age = now - self.last_state_mono
        if age > self.cfg["state_timeout_s"]:
            self._stale_verdict()        # an earlier one that states ended: ERROR now
            self.stale = True
            self.counters["stale_events"] += 1
            # a notice, not an answer (vector.x, interfaces.CMD_NOTICE_PASSIVE): u = 0 with the
            # stamp of the last state answered
            self.pub.publish(self.cmd_cdr.encode(self.last_sec, self.last_nanosec,
                                                 CMD_NOTICE_PASSIVE, 0.0, 0.0))
            self.last_u = 0.0            # what the plant applies once its timeout ends
            # ERROR, unless the plant's last status says its drive has ended (_stale_verdict)
            self._stale_report = (now, age, dict(self.counters))
            self._stale_verdict()

    def _poll_plant(self) -> None:
        """Take the pending /diagnostics statuses (caller holds ``_status_lock``); from this
        namespace's plant's newest, set ``drive_ended`` (its text) if that status says its
        drive has ended, else None: the simulator's sim_time_s >= drive_duration_s > 0, the
        driver's device flag DRIVE_COMPLETE (``hw_flags``). INFO once when the plant says
        so."""
        while (r := self.plant_status.take()) is not None:
            for st in r[0].status:
                if st.hardware_id not in self._plant_ids:
                    continue
                v = {kv.key: kv.value for kv in st.values}
                try:
                    end_s, t_s = float(v.get("drive_duration_s", 0)), float(v["sim_time_s"])
                except (KeyError, ValueError):
                    end_s = t_s = 0.0
                done = 0 < end_s <= t_s or "DRIVE_COMPLETE" in v.get("hw_flags", "").split("|")
                text = (f"drive ended: {st.hardware_id.rsplit('/', 1)[-1]} finished its "
                        f"{t_s:g} s drive; output u = 0") if done else None
                if text and not self.drive_ended:
                    self.get_logger().info(text)
                self.drive_ended = text

    def _stale_verdict(self, final: bool = False) -> None:
        """Report the stale state waiting in ``_stale_report``: OK ("drive ended: ...") if
        the plant's newest status says its drive has ended, else ERROR -- once states come
        again, ``END_OF_DRIVE_WAIT_S`` after it began, or now (``final``, at exit)."""
        with self._status_lock:
            if self._stale_report is None:
                return
            self._poll_plant()
            t0, age, counters = self._stale_report
            if self.drive_ended:
                self._stale_report = None
                self.diag.publish(OK, self.drive_ended, counters)
            elif final or not self.stale or time.monotonic() - t0 >= END_OF_DRIVE_WAIT_S:
                self._stale_report = None
                self.diag.publish(ERROR, f"stale state: no {TOPICS.state} for "
                                  f"{age * 1e3:.0f} ms; output u = 0", counters)

    def _publish_diagnostics(self) -> None:
        c = self.counters
        values = dict(c, controller=self.law.name, u_max_abs=self.u_max_abs,
                      K=" ".join(f"{k:.6g}" for k in self.K))
        law = self.law
        if law.name == "mpc":     # its solves; a fallback answered with the LQR command
            p50, p99 = law.solve_percentiles_s()
            values.update(mpc_solves=law.solves, mpc_fallbacks=law.fallbacks,
                          mpc_stroke_active=law.stroke_active,
                          mpc_solve_p50_ms=round(p50 * 1e3, 4),
                          mpc_solve_p99_ms=round(p99 * 1e3, 4),
                          mpc_solve_max_ms=round(law.solve_s_max * 1e3, 4))
        values["lifecycle"] = self.lifecycle_state
        self._stale_verdict()            # a stale state waiting for the plant's word
        with self._status_lock:
            self._poll_plant()
            ended, waiting = self.drive_ended, self._stale_report is not None
        if not self.active:
            level, msg = WARN, f"lifecycle {self.lifecycle_state}: not answering states"
        elif ended:
            level, msg = OK, ended
        elif self.stale and waiting:
            level, msg = WARN, (f"no {TOPICS.state}; output u = 0; waiting for the plant's "
                                "status (the end of the drive, or a stale state)")
        elif self.stale:
            level, msg = ERROR, f"stale state: no {TOPICS.state}; output u = 0"
        elif self.last_state_mono == 0.0:
            level, msg = WARN, f"waiting for {TOPICS.state}"
        elif c["state_nonfinite"] or c["state_malformed"] or c["state_frame"]:
            level, msg = WARN, ("running; non-finite states were answered with u = 0, "
                                "malformed or wrong-frame ones dropped")
        else:
            level, msg = OK, f"running {self.law.name}"
        self.diag.publish(level, msg, values)


_OFF = make_controller("passive").level


def _has_memory(law) -> bool:
    """A law whose answer depends on the states before (a PID, a road-level reference):
    every state must reach it, answered or not."""
    return getattr(law, "stateful", False) or law.level.active


def _state_feedback_warm_up() -> None:
    """Compile (or load) the state feedback's kernel before the loop."""
    law = make_controller("lqr")
    level_feedback(law.K, law.level_Af, law.level_Bf, law.level_s.copy(), np.zeros(7),
                   np.zeros(7), 0.05, 0.8)


def _stepwise(law) -> bool:
    """The MPC and the PID: laws that compute u themselves (``law.command``)."""
    return not isinstance(law, StateFeedback)


def _gain(law) -> np.ndarray:
    """(7,) gain of a state feedback; of the MPC, its fallback LQR gain; else zeros."""
    return np.ascontiguousarray(getattr(law, "K", np.zeros(7)), dtype=float)


def _warm_up(law) -> None:
    """Run a stepwise law's first solves before the loop (DAQP's first call is slow)."""
    if _stepwise(law):
        for _ in range(50):
            law.command(np.zeros(7))
        law.reset()


def _describe(law, K: np.ndarray) -> str:
    if law.name == "mpc":
        st = law.design.settings
        return (f"mpc: horizon {st.horizon} x {st.step_s * 1e3:g} ms, stroke within "
                f"{(law.stroke_limit_m - law.stroke_margin_m) * 1e3:g} mm in the prediction;"
                f" LQR fallback K = {np.array2string(K, precision=4)}")
    if law.name == "pid":
        return f"pid: {law}"
    return f"{law.name}: K = {np.array2string(K, precision=4)}"


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

"""``lqr_controller`` node: the law of :class:`~seat_control.runtime.LawRuntime` answers
each /seat/state sample on a loop thread that waits on the state subscription itself (no
executor on the 1 kHz path). A command carries the stamp of its state. A weight changed at
run time redesigns on a worker and swaps in between two states. A stale state gives u = 0
and an ERROR, unless the plant says its drive ended (INFO; seat_control.drive_end).
"""
from __future__ import annotations

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState

from seat_common.cdr import JointStateView
from seat_common.interfaces import (CMD_FALLBACK_LQR, CMD_NOTICE_PASSIVE, CONTROL_PUB,
                                    CONTROL_SUB, TOPICS, QosSpec)
from seat_common.lifecycle import ManagedNode
from seat_common.loop import freeze_gc
from seat_common.messages import vector_template
from seat_common.node import (ERROR, OK, WARN, Diagnostics, StartupError, apply_rt_params,
                              declare_params, flush_publishers, qos_profile, run_node)
from seat_common.polling import PolledSubscription, SubscriptionWaiter
from seat_control.drive_end import PLANT_NODES, PlantWatch, controller_status
from seat_control.nodes.controller_params import (CONTROLLER_PARAMS, DESIGN_KEYS,
                                                  DYNAMIC_KEYS, KALMAN_SUB, PLANT_STATUS_SUB,
                                                  plain_value)
from seat_control.runtime import (LawRuntime, Redesigner, accel_z, check_design,
                                  describe_law, design_law, has_memory, stroke_sample_m)

__all__ = ["ControllerNode", "CONTROLLER_PARAMS", "main"]


_LEVELS = {"OK": OK, "WARN": WARN, "ERROR": ERROR}


class ControllerNode(ManagedNode):
    """The controller as a managed node: ``configure`` designs the law from the current
    parameters (refused, with the reason logged, if the design fails: an explicit ``K`` that
    does not stabilise the seat, for instance); ``activate`` starts answering the states;
    ``deactivate`` stops answering and sends the plant a fail-passive notice (u = 0)."""

    def __init__(self) -> None:
        super().__init__("lqr_controller")
        self.cfg = declare_params(self, CONTROLLER_PARAMS, dynamic=DYNAMIC_KEYS)
        # the process part of the real-time settings (mlockall takes most of a second) before
        # the endpoints exist: the plant starts stepping once it sees them
        self._rt_applied = apply_rt_params(self, self.cfg, thread=False)
        self.counters = dict(states=0, commands=0, state_nonfinite=0, state_malformed=0,
                             state_frame=0, stale_events=0, saturated=0, redesigns=0,
                             redesign_failures=0, states_skipped=0, wakeups=0,
                             imu_unmatched=0, states_inactive=0)
        try:
            self.rt = LawRuntime(self.cfg, self.counters)
        except ValueError as exc:
            raise StartupError(f"lqr_controller: {exc}") from None
        if self.rt.kf is not None:           # the sensors the filter is fed from, by stamp
            from sensor_msgs.msg import Imu
            qos = qos_profile(self._sample_qos())   # a real seat: stroke from /seat/stroke
            self.kf_sources = tuple(
                (PolledSubscription(self, typ, topic, qos), self.rt.slots[name], read)
                for name, typ, topic, read in (
                    ("seat_accel", Imu, TOPICS.imu, accel_z),
                    ("floor_accel", Imu, TOPICS.floor_imu, accel_z),
                    ("stroke", JointState, TOPICS.stroke, stroke_sample_m)))
            self.rt.drain = self._drain_sensors
            self.get_logger().info(self.rt.describe_kalman())
        # 1 s of commands kept for reliable readers that fall behind (the recorder); the
        # plant reads best effort depth 1, so this queues nothing on the control path
        q = qos_profile(CONTROL_PUB)
        q.depth = 1000
        self.pub = self.create_publisher(Vector3Stamped, TOPICS.command, q)
        self.diag = Diagnostics(self)
        # the loop thread waits on the state subscription itself (seat_common.polling): one
        # wake-up per state, no executor on the 1 kHz path; raw bytes, no message object
        self.state_sub = PolledSubscription(self, JointState, TOPICS.state,
                                            qos_profile(self._sample_qos()), raw=True)
        self.frame_id = self.cfg["frame_id"]
        self.cmd_cdr = vector_template(self.frame_id)   # the 1 kHz answer, as CDR
        self.last_sec = self.last_nanosec = 0           # stamp of the last state answered
        self.last_state_mono = 0.0
        self.stale = False
        self.active = False             # lifecycle: answer states only while active
        self._redesigner = Redesigner(self._redesign)
        self.add_on_set_parameters_callback(self._on_params)
        # the plant's statuses, polled by the watchdog and the status timer (no executor):
        # its last one says whether the silence after its last state is the end of the drive
        self.plant_status = PolledSubscription(self, DiagnosticArray, "/diagnostics",
                                               qos_profile(PLANT_STATUS_SUB))
        ns = self.get_namespace().rstrip("/")
        self.watch = PlantWatch({f"{ns}/{n}" for n in PLANT_NODES}, self.plant_status.take,
                                self.get_logger().info)
        self.create_timer(1.0, self._publish_diagnostics)
        self._running = True
        self._loop_ready = threading.Event()   # set by the loop thread, ready to answer
        self._thread = threading.Thread(target=self._loop, name="controller_loop", daemon=True)
        self.get_logger().info(f"controller {describe_law(self.law)}")

    law = property(lambda self: self.rt.law)
    K = property(lambda self: self.rt.K)
    kf = property(lambda self: self.rt.kf)
    kf_matcher = property(lambda self: self.rt.kf_matcher)
    stroke_limit_m = property(lambda self: self.rt.stroke_limit_m)
    stroke_taper = property(lambda self: self.rt.stroke_taper)

    def _sample_qos(self) -> QosSpec:
        """QoS of the sample subscriptions: with the estimator, or a law with memory, every
        sample matters (deep); in lockstep none may be lost (reliable)."""
        deep = self.cfg["estimator"] == "kalman" or has_memory(self.rt.running[0])
        base = KALMAN_SUB if deep else CONTROL_SUB
        return QosSpec("reliable", base.durability, base.depth) if self.cfg["lockstep"] \
            else base

    def on_spin_start(self) -> None:
        self.autostart()

    # -------------------------------------------------------------- lifecycle
    def configure_node(self) -> None:
        """Design from the parameters as they are now (a change made while unconfigured
        counts); the running law changes only if the design succeeds."""
        from rclpy.exceptions import ParameterUninitializedException
        cfg = dict(self.cfg)
        for name in DYNAMIC_KEYS:
            try:
                cfg[name] = plain_value(self.get_parameter(name).value)
            except ParameterUninitializedException:   # declared without a value (K = [])
                continue
        # a ValueError refuses the transition, with its reason logged
        self.rt.install(cfg, self._design(cfg))
        self.cfg = cfg
        self.rt.set_guard(cfg["stroke_limit_m"], cfg["stroke_taper"])
        # the loop thread starts now, not at activation: its real-time settings, the gc
        # freeze and its wait set's first pass must not delay the first states of a drive
        if not self._thread.is_alive():
            self._thread.start()
        if not self._loop_ready.wait(10.0):
            self.get_logger().warning("the loop thread took over 10 s to start")
        self.get_logger().info(f"configured {describe_law(self.law)}")

    def activate_node(self) -> None:
        self.last_state_mono = 0.0      # no watchdog until the first state after activation
        self.stale = False
        self.rt.reset()                 # a PID, the road level start again from rest
        self.active = True
        if not self._thread.is_alive():
            self._thread.start()

    def deactivate_node(self) -> None:
        self.active = False
        if self.last_state_mono:        # tell the plant: u = 0 from now on
            self._notice_passive()

    def _notice_passive(self) -> None:
        """A notice, not an answer (vector.x = CMD_NOTICE_PASSIVE): u = 0 from now on, with
        the stamp of the last state answered."""
        self.pub.publish(self.cmd_cdr.encode(self.last_sec, self.last_nanosec,
                                             CMD_NOTICE_PASSIVE, 0.0, 0.0))
        self.rt.last_u = 0.0

    def on_exit(self) -> None:
        self._running = False
        self._redesigner.stop()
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
        take, rt = self.state_sub.take, self.rt
        timeout_s = self.cfg["state_timeout_s"]
        c = self.counters
        self._loop_ready.set()
        while self._running and self.context.ok():
            c["wakeups"] += 1
            if not waiter.wait(timeout_s):
                if self.active:
                    self._watchdog()
                continue
            s = rt.newest(take, self.active)
            if s is not None and (r := rt.answer_state(s)) is not None:
                self._answered(s, r[0], r[1])

    # -------------------------------------------------------------- design
    @staticmethod
    def _design(cfg: dict):
        try:
            return design_law(cfg)
        except ValueError as exc:
            raise StartupError(f"lqr_controller: {exc}") from None

    def _on_params(self, params):
        from rcl_interfaces.msg import SetParametersResult

        from seat_common.node import reject_invalid
        # rclpy calls this before declare_params' range check (the last callback added runs
        # first): validate here too, then act
        ok = reject_invalid(self, CONTROLLER_PARAMS, params)
        if not ok.successful:
            return ok
        self.rt.update_guard({p.name: p.value for p in params})
        changes = {p.name: plain_value(p.value) for p in params if p.name in DESIGN_KEYS}
        if not changes:
            return SetParametersResult(successful=True)
        cfg = dict(self.cfg, **changes)
        try:
            check_design(cfg)            # cheap; the Riccati solve runs on the worker
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=f"lqr_controller: {exc}")
        self._redesigner.post(cfg)
        return SetParametersResult(successful=True)

    def _redesign(self, cfg: dict) -> None:
        try:
            self.rt.install(cfg, self._design(cfg))   # ValueError: the filter refuses it
        except ValueError as exc:
            self.counters["redesign_failures"] += 1
            self.get_logger().error(f"redesign refused, keeping the old gain: {exc}")
            return
        self.cfg = cfg
        self.counters["redesigns"] += 1
        self.get_logger().info(f"redesigned {describe_law(self.law)}")

    # -------------------------------------------------------------- control
    def _drain_sensors(self) -> None:
        """Put the pending sensor samples into the filter's matcher, by stamp."""
        put = self.rt.kf_matcher.put
        for sub, slot, read in self.kf_sources:
            while (r := sub.take()) is not None:
                st = r[0].header.stamp
                put(slot, st.sec * 1_000_000_000 + st.nanosec, read(r[0]))

    def _answered(self, msg: JointStateView, u: float, fallback: bool) -> None:
        """Send ``u`` [-] for state ``msg``, with its stamp (vector.y: CMD_FALLBACK_LQR when
        the MPC answered with the LQR command)."""
        self.last_sec, self.last_nanosec = msg.sec, msg.nanosec
        self.pub.publish(self.cmd_cdr.encode(msg.sec, msg.nanosec, 0.0,
                                             CMD_FALLBACK_LQR if fallback else 0.0, u))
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
            self._notice_passive()       # what the plant applies once its timeout ends
            # ERROR, unless the plant's last status says its drive has ended
            self.watch.open(now, age, self.counters)
            self._stale_verdict()

    def _stale_verdict(self, final: bool = False) -> None:
        """Publish the verdict on a stale state waiting for the plant's word, once known."""
        v = self.watch.verdict(time.monotonic(), self.stale, final)
        if v is not None:
            self.diag.publish(_LEVELS[v[0]], v[1], v[2])

    def _publish_diagnostics(self) -> None:
        values = dict(self.counters, lifecycle=self.lifecycle_state, **self.rt.status_values())
        self._stale_verdict()            # a stale state waiting for the plant's word
        ended, waiting = self.watch.state()
        level, msg = controller_status(
            active=self.active, lifecycle=self.lifecycle_state, drive_ended=ended,
            stale=self.stale, waiting=waiting, answered_any=self.last_state_mono != 0.0,
            counters=self.counters, law_name=self.law.name)
        self.diag.publish(_LEVELS[level], msg, values)


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

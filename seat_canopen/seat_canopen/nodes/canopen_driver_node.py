"""``seat_canopen`` node: any CiA 402 servo drive behind the simulator's topics.

The ROS adapter of :class:`seat_canopen.driver.CanopenDriver` (the logic, no rclpy): it
declares the parameters (:mod:`.canopen_params`), publishes /seat/imu, /bus/floor_imu,
/bus/tyre_force (with the emulator's state block) or /seat/stroke (without), /seat/state,
/seat/applied, /clock (lockstep) and /diagnostics, and hands each /seat/actuator_cmd to the
driver from its own command thread, the pinned controller's only (its publisher GID:
:mod:`seat_common.gid_take`, :mod:`seat_common.publisher_pin`). The lifecycle drives the CiA 402 power state machine:
configure (NMT pre-operational, identity and 0x6502 checks, SDO configuration), activate
(NMT operational, Shutdown, Switch on; Enable operation once the graph is complete),
deactivate (zero torque, Disable operation), cleanup (NMT stop). See docs/hardware.md.
"""
from __future__ import annotations

import math
import threading

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from seat_common.cdr import CdrError, read_vector3_stamped
from seat_common.gid_take import GidSubscription, watch_publishers
from seat_common.interfaces import (CLOCK_QOS, CMD_NOTICE_PASSIVE, CONTROL_SUB, FRAME_BODY,
                                    LOCKSTEP_SUB, RECORDED_PUB, STATE_JOINTS, TOPICS)
from seat_common.lifecycle import ManagedNode
from seat_common.messages import TYRE_FRAME, imu_message
from seat_common.node import (ERROR, OK, WARN, Diagnostics, StartupError, apply_rt_params,
                              apply_rt_settings, declare_params, flush_publishers,
                              mark_finished, qos_profile, run_node)
from seat_common.polling import SubscriptionWaiter
from seat_common.publisher_pin import parse_gid

from ..driver import CanopenDriver, LinkError
from ..link import Sample
from .canopen_params import CANOPEN_PARAMS, link_config

__all__ = ["CanopenDriverNode", "main"]

_LEVEL = {"OK": OK, "WARN": WARN, "ERROR": ERROR}
_NAN3 = [math.nan, math.nan, math.nan]


class CanopenDriverNode(ManagedNode):
    """The ``seat_canopen`` node (see the module)."""

    def __init__(self) -> None:
        super().__init__("seat_canopen")
        cfg = declare_params(self, CANOPEN_PARAMS)
        self.cfg = cfg
        dt_s = 1.0 / cfg["rate_hz"]
        if cfg["max_torque_pm"] * 1e-3 <= 0:
            raise StartupError("seat_canopen: parameter max_torque_pm must be > 0")
        try:
            lc = link_config(cfg)
            gid = parse_gid(cfg["command_publisher_gid"])
        except (TypeError, ValueError) as exc:
            raise StartupError(f"seat_canopen: {exc}") from None
        self.drv = CanopenDriver(
            lc, self, cfg["ka"], max(1, int(round(cfg["command_timeout_s"] / dt_s))),
            int(round(cfg["duration_s"] / dt_s)) if cfg["duration_s"] else 0,
            max(1, int(round(cfg["clock_period_s"] / dt_s))), cfg["wait_for_graph_s"], gid)
        q = qos_profile(RECORDED_PUB)
        pub = self.create_publisher
        self.pub_imu = pub(Imu, TOPICS.imu, q)
        self.pub_floor = pub(Imu, TOPICS.floor_imu, q)
        self.pub_tyre = pub(WrenchStamped, TOPICS.tyre, q) if cfg["state_block"] else None
        self.pub_stroke = None if cfg["state_block"] else pub(JointState, TOPICS.stroke, q)
        self.pub_state = pub(JointState, TOPICS.state, q)
        self.pub_applied = pub(Vector3Stamped, TOPICS.applied, q)
        self.pub_clock = pub(Clock, "/clock", qos_profile(CLOCK_QOS)) if cfg["lockstep"] \
            else None
        self.diag = Diagnostics(self)
        self.cmd_sub = GidSubscription(self, Vector3Stamped, TOPICS.command, qos_profile(
            LOCKSTEP_SUB if cfg["lockstep"] else CONTROL_SUB))     # with the sender's GID
        fid = cfg["frame_id"]
        self.imu_msg = imu_message(fid, cfg["accel_noise_std"])
        self.floor_msg = imu_message(FRAME_BODY, cfg["accel_noise_std"])
        self.state_msg = JointState()
        self.state_msg.header.frame_id = fid
        self.state_msg.name = list(STATE_JOINTS)
        self.stroke_msg = JointState()
        self.stroke_msg.header.frame_id = FRAME_BODY
        self.stroke_msg.name = ["seat_stroke"]
        self.tyre_msg = WrenchStamped()
        self.tyre_msg.header.frame_id = TYRE_FRAME
        self.applied_msg = Vector3Stamped()
        self.applied_msg.header.frame_id = fid
        self.clock_msg = Clock()
        self.cmd_frame = 0
        self.exit_code = 0
        self._running = True
        self._cmd_thread = threading.Thread(target=self._command_loop, name="canopen_cmd",
                                            daemon=True)
        self._cmd_thread.start()
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(0.1, lambda: self.drv.observe_publishers(  # pin; name strangers
            watch_publishers(self, self.drv.pin, TOPICS.command)))
        self.get_logger().info(f"CANopen driver for drive {cfg['node_id']} on "
                               f"{cfg['interface']} {cfg['channel']}, {cfg['rate_hz']:g} Hz"
                               + (", lockstep" if cfg["lockstep"] else ""))

    # ------------------------------------------------------------------ lifecycle
    def on_spin_start(self) -> None:
        if self.get_parameter("autostart").value and not self.autostart():
            self.exit_code = 2            # started by hand on a drive it cannot bring up
            mark_finished(self)

    def configure_node(self) -> None:
        try:
            self.drv.configure()
        except LinkError as exc:
            raise StartupError(f"seat_canopen: {exc}") from None

    def activate_node(self) -> None:
        try:
            self.drv.activate()
        except LinkError as exc:
            raise StartupError(f"seat_canopen: {exc}") from None
        self._realtime()

    def _realtime(self) -> None:
        """The real-time profile (RT_PARAMS) on the bus path: the bus's receive thread (it
        publishes each sample), the SYNC thread and the heartbeat task."""
        cfg = self.cfg
        if not cfg["rt_priority"]:
            return
        done = apply_rt_params(self, cfg, None, process=True, thread=False)
        for t in threading.enumerate():
            if t.name.startswith(("Notifier for bus", "canopen_sync", "Cyclic send task")):
                done += apply_rt_settings(self, cfg["rt_priority"], -1, False, t.native_id)
        if done:
            self.get_logger().info("real-time settings (bus path): " + ", ".join(
                dict.fromkeys(done)))

    def deactivate_node(self) -> None:
        self.drv.deactivate()

    def cleanup_node(self) -> None:
        self.drv.cleanup()

    # ------------------------------------------------------------------ DriverPort
    def publish_sample(self, k: int, sec: int, nsec: int, s: Sample) -> None:
        st = self.state_msg
        stamp = st.header.stamp
        stamp.sec, stamp.nanosec = sec, nsec
        imu = self.imu_msg
        imu.header.stamp = stamp
        imu.linear_acceleration.z = s.seat_accel_m_s2
        self.pub_imu.publish(imu)
        fm = self.floor_msg
        fm.header.stamp = stamp
        fm.linear_acceleration.z = s.floor_accel_m_s2
        self.pub_floor.publish(fm)
        x = s.state
        if x is not None:
            ty = self.tyre_msg
            ty.header.stamp = stamp
            ty.wrench.force.z = s.tyre_n
            self.pub_tyre.publish(ty)
            st.position = [x[0], x[2], x[4]]
            st.velocity = [x[1], x[3], x[5]]
            st.effort = [x[6], 0.0, s.tyre_n]
        else:                            # a real seat: no absolute position is measured
            sm = self.stroke_msg
            sm.header.stamp = stamp
            sm.position = [s.stroke_m]
            sm.effort = [s.force_n]
            self.pub_stroke.publish(sm)
            st.position = _NAN3
            st.velocity = _NAN3
            st.effort = [s.force_n, 0.0, math.nan]
        self.pub_state.publish(st)

    def publish_applied(self, k: int, sec: int, nsec: int, u: float, why: int,
                        age: int) -> None:
        m = self.applied_msg
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        m.vector.x, m.vector.y, m.vector.z = float(why), float(age), float(u)
        self.pub_applied.publish(m)

    def publish_clock(self, sec: int, nsec: int) -> None:
        c = self.clock_msg
        c.clock.sec, c.clock.nanosec = sec, nsec
        self.pub_clock.publish(c)

    def _sample_pubs(self) -> list:
        return [p for p in (self.pub_imu, self.pub_floor, self.pub_tyre, self.pub_stroke,
                            self.pub_state, self.pub_applied) if p is not None]

    def flush_readers(self) -> bool:
        return bool(flush_publishers(self._sample_pubs(), timeout_s=20.0))

    def graph_ready(self) -> str:
        cfg = self.cfg
        n = cfg["min_subscribers"]
        ctrl = not cfg["require_controller"] or (             # the controller is pinned
            self.drv.pin.gid is not None and self.pub_state.get_subscription_count() > 0)
        if ctrl and self.pub_state.get_subscription_count() >= n \
                and self.pub_imu.get_subscription_count() >= n:
            return ""
        return (f"controller on {TOPICS.command} and {n} subscriber(s) on {TOPICS.state} "
                f"and {TOPICS.imu}")

    def event(self, level: str, text: str) -> None:
        log = self.get_logger()
        if level == "ERROR":
            log.error(text)
            self.diag.publish(ERROR, text, self.drv.values())
        elif level == "WARN":
            log.warning(text)
        else:
            log.info(text)

    def drive_complete(self) -> None:
        """The end of the drive: zero torque, the last samples flushed, the node ends."""
        try:
            self.drv.deactivate()
        except Exception as exc:  # noqa: BLE001  (the drive may be gone: say it, end anyway)
            self.get_logger().warning(f"disable at the end of the drive: {exc}")
        flush_publishers(self._sample_pubs(), timeout_s=10.0)
        self._publish_diagnostics()
        mark_finished(self)

    def fail(self, text: str) -> None:
        self.get_logger().error(text)
        self.exit_code = 1
        self._publish_diagnostics()
        mark_finished(self)

    # ------------------------------------------------------------------ commands
    def _command_loop(self) -> None:
        cfg = self.cfg
        apply_rt_settings(self, cfg["rt_priority"], -1, False, threading.get_native_id())
        waiter = SubscriptionWaiter(self, [self.cmd_sub])
        take, admit, offer = self.cmd_sub.take, self.drv.admit, self.drv.offer
        fid = cfg["frame_id"]
        while self._running and self.context.ok():
            if not waiter.wait(0.05):
                continue
            while (r := take()) is not None:
                if not admit(r[2]):          # a stranger's: refused, never sent
                    continue
                try:
                    sec, nsec, frame, notice, _y, u = read_vector3_stamped(r[0])
                except CdrError:
                    frame, notice = None, 0.0    # malformed: not for this frame
                if notice == CMD_NOTICE_PASSIVE:
                    continue
                if frame != fid:
                    self.cmd_frame += 1
                    continue
                offer(sec * 1_000_000_000 + nsec, u, r[1])

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        level, text = self.drv.status()
        v = self.drv.values()
        v.update(cmd_frame=self.cmd_frame, lifecycle=self.lifecycle_state)
        self.diag.publish(_LEVEL[level], text, v)

    def on_exit(self) -> None:
        self._running = False
        try:
            self.drv.cleanup()
        except Exception:  # noqa: BLE001
            pass
        if self._cmd_thread.is_alive():
            self._cmd_thread.join(timeout=1.0)
        self.cmd_sub.destroy()


def main(args=None) -> int:
    """Run the node until SIGINT/SIGTERM or the end of the drive; return the exit code."""
    return run_node(CanopenDriverNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

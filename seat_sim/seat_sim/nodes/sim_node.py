"""``seat_sim`` node: the hardware stand-in. The drive of :class:`seat_sim.drive.PlantDrive`
steps the plant at 1 kHz of simulated time on a dedicated thread, in real time (sleeping to
absolute deadlines, as ros2_control does) or in lockstep; this node is its port to ROS.

Subscribes: /road/profile (road chunks), /seat/actuator_cmd (u in [-1, 1]).
Publishes:  /seat/imu, /seat/state, /bus/tyre_force, /bus/floor_imu, /seat/applied (the
            command applied at every step, and why), /diagnostics, and in lockstep /clock.
See docs/interfaces.md.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from seat_common.cdr import CdrError, RoadChunkReader, read_vector3_stamped
from seat_common.interfaces import (CLOCK_QOS, CMD_NOTICE_PASSIVE, CONTROL_SUB, FRAME_BODY,
                                    LOCKSTEP_SUB, RECORDED_PUB, ROAD_QOS, TOPICS)
from seat_common.lifecycle import ManagedNode
from seat_common.lockstep import LOCKSTEP_FLUSH_S, LOCKSTEP_WAIT_READERS
from seat_common.loop import freeze_gc
from seat_common.messages import imu_template, state_template, tyre_template, vector_template
from seat_common.node import (ERROR, OK, WARN, Diagnostics, apply_rt_params, declare_params,
                              flush_publishers, mark_finished, qos_profile, run_node,
                              unacknowledged)
from seat_common.gid_take import GidSubscription, watch_publishers
from seat_common.polling import SubscriptionWaiter
from seat_common.publisher_pin import PublisherPin, parse_gid
from seat_sim.drive import PlantDrive, graph_missing, plant_status
from seat_sim.kernels import warm_up
from seat_sim.model import FA, Z1, Z1D, Z2, Z2D, Z3, Z3D
from seat_sim.nodes.sim_params import SIM_PARAMS

__all__ = ["SimNode", "SIM_PARAMS", "main"]

#: Samples each 1 kHz publisher keeps for reliable readers that fall behind (2 s): a reader
#: stalled longer loses samples. Not more: with a reader that does not acknowledge
#: (SIGKILLed, until its lease ends) every publish on a full history walks that reader's
#: pending changes (Fast DDS ReaderProxy::change_has_been_removed): with 10000 the loop
#: thread took 70 % of a core and its executor 100 % in the fault suite.
_SAMPLE_HISTORY = 2000
_LEVELS = {"OK": OK, "WARN": WARN, "ERROR": ERROR}


class SimNode(ManagedNode):
    """The plant as a managed node: ``activate`` starts the drive (the first time, once the
    graph is complete) and enables the command path; ``deactivate`` applies u = 0 from the
    next step on (reason ``inactive`` in /seat/applied) while the physics steps on;
    ``cleanup`` ends the drive, and a new configure + activate starts a new one from rest."""

    def __init__(self) -> None:
        super().__init__("seat_sim")
        cfg = self.cfg = declare_params(self, SIM_PARAMS)
        d = self.drive = PlantDrive.from_config(cfg)
        self.device, self.rules, self.dt_s, self.dt_ns = d.device, d.rules, d.dt_s, d.dt_ns
        self.counters = self.drive.counters   # the device's and the drive's, and the node's
        self.counters.update(cmd_received=0, cmd_frame=0, road_malformed=0, cmd_conflicts=0,
                             cmd_notices=0)
        warm_up()
        q = qos_profile(RECORDED_PUB)
        q.depth = _SAMPLE_HISTORY
        self.pub_imu = self.create_publisher(Imu, TOPICS.imu, q)
        self.pub_state = self.create_publisher(JointState, TOPICS.state, q)
        self.pub_tyre = self.create_publisher(WrenchStamped, TOPICS.tyre, q)
        self.pub_floor = self.create_publisher(Imu, TOPICS.floor_imu, q)
        self.pub_applied = self.create_publisher(Vector3Stamped, TOPICS.applied, q)
        self.diag = Diagnostics(self)
        # the loop thread takes commands with their publisher's GID (seat_common.gid_take):
        # lockstep reliable (no answer lost), real time best effort depth 1 (never stale)
        self.pin = PublisherPin(parse_gid(cfg["command_publisher_gid"]))  # ValueError: 1 line
        self.cmd_sub = GidSubscription(self, Vector3Stamped, TOPICS.command,
                                       qos_profile(LOCKSTEP_SUB if cfg["lockstep"]
                                                   else CONTROL_SUB))
        self.waiter = None
        if cfg["lockstep"]:
            from rosgraph_msgs.msg import Clock
            self.pub_clock = self.create_publisher(Clock, "/clock", qos_profile(CLOCK_QOS))
            self.clock_msg = Clock()
        self.road_reader = RoadChunkReader()
        self.create_subscription(JointTrajectory, TOPICS.road, self._on_road,
                                 qos_profile(ROAD_QOS), raw=True)
        # the 1 kHz messages are published as pre-serialised CDR (seat_common.cdrtemplate)
        self.state_cdr = state_template(cfg["frame_id"])
        self.imu_cdr = imu_template(cfg["frame_id"], cfg["accel_noise_std"])
        self.floor_cdr = imu_template(FRAME_BODY, cfg["accel_noise_std"])
        self.applied_cdr = vector_template(cfg["frame_id"])
        self.tyre_cdr = tyre_template()
        self.exit_code = 0
        self._ending = False       # a cleanup is ending the drive: the node stays up
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(0.1, self._check_command_publishers)
        self._thread = threading.Thread(target=self._loop, name="seat_sim_loop", daemon=True)
        self.get_logger().info(
            f"plant ready: dt={self.dt_s * 1e3:g} ms, command timeout "
            f"{self.rules.timeout_steps} steps, duration {cfg['duration_s'] or 'unbounded'} s")

    # ---------------------------------------------------------------- callbacks
    def _on_road(self, data: bytes) -> None:
        """A road chunk as CDR bytes (no message object: a 100-point chunk is read in ~50 us
        instead of ~1.5 ms of deserialisation holding the GIL the loop needs)."""
        try:
            self.drive.road.put(*self.road_reader.read(data))
        except CdrError as exc:
            self.counters["road_malformed"] += 1
            self.get_logger().warning(f"malformed chunk on {TOPICS.road} dropped: {exc}",
                                      throttle_duration_sec=5.0)

    def take_commands(self) -> None:
        """Hand the pinned controller's pending commands to the drive (loop thread); refuse
        and count every other publisher's."""
        c, frame, rules, admit = self.counters, self.cfg["frame_id"], self.rules, self.pin.admit
        while (r := self.cmd_sub.take()) is not None:
            if not admit(r[2]):
                rules.refuse_stranger()     # never applied (docs/safety.md)
                continue
            c["cmd_received"] += 1
            try:
                sec, nsec, frame_id, notice, _y, u = read_vector3_stamped(r[0])
            except CdrError:
                frame_id, notice = None, 0.0    # malformed: counted as not for this frame
            if notice == CMD_NOTICE_PASSIVE:
                c["cmd_notices"] += 1   # the controller says it went passive: not an answer
            elif frame_id != frame:
                c["cmd_frame"] += 1     # not a command for this seat's frame
                rules.refused += 1
            else:
                self.drive.offer(sec * 1_000_000_000 + nsec, u, r[1])

    def _check_command_publishers(self) -> None:
        """Pin the controller; while a stranger publishes commands: an ERROR naming it (its
        commands are refused, control goes on)."""
        if watch_publishers(self, self.pin, TOPICS.command) == "stranger":
            self.counters["cmd_conflicts"] += 1
            self.diag.publish(ERROR, self.pin.error(TOPICS.command), dict(self.counters))

    # ---------------------------------------------------------------- lifecycle
    def on_spin_start(self) -> None:
        self.autostart()

    def activate_node(self) -> None:
        self.drive.actuator_on = True
        if self._ending:                           # a drive ended by cleanup: a new one
            self._join_drive()
            self._ending, self.drive.running = False, True
            self._thread = threading.Thread(target=self._loop, name="seat_sim_loop",
                                            daemon=True)
        if not self._thread.is_alive() and self._thread.ident is None:
            self._thread.start()

    def deactivate_node(self) -> None:
        self.drive.actuator_on = False   # u = 0 from the next step (inactive_from_step)

    def cleanup_node(self) -> None:
        """End the drive but not the node: ``_ending`` stays set until the next activate
        starts a new drive, so a loop still flushing cannot end the process (``_finish``)."""
        self._ending = True
        self.drive.running = False
        self._join_drive()

    def _join_drive(self) -> None:
        # the loop's end is bounded: its last flush waits at most 10 s (flush_publishers)
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=15.0)

    def _wait_for_graph(self) -> bool:
        cfg, deadline = self.cfg, time.monotonic() + self.cfg["wait_for_graph_s"]
        while self.drive.running:
            n_cmd = self.count_publishers(TOPICS.command) if self.pin.gid else 0  # pinned
            missing = graph_missing(self.drive.road.hi, n_cmd,
                                    self.pub_state.get_subscription_count(),
                                    self.pub_imu.get_subscription_count(),
                                    cfg["require_controller"], cfg["min_subscribers"])
            if not missing:
                return True
            if time.monotonic() >= deadline:
                self.get_logger().error(f"no {missing} after {cfg['wait_for_graph_s']} s; "
                                        "exiting")
                self.diag.publish(ERROR, f"waiting for {missing} timed out", {})
                self.exit_code = 3
                break
            time.sleep(0.01)
        return False

    def _loop(self) -> None:
        cfg, drive = self.cfg, self.drive
        applied = apply_rt_params(self, cfg, threading.get_native_id())
        if applied:
            self.get_logger().info("real-time settings: " + ", ".join(applied))
        if self._wait_for_graph():
            time.sleep(0.2)  # let the last discovery handshakes settle before sample 0
            self.get_logger().info("graph complete: stepping")
            if cfg["freeze_gc"]:
                freeze_gc()
            drive.start()
            self.waiter = SubscriptionWaiter(self, [self.cmd_sub])
            if cfg["lockstep"]:
                drive.run_lockstep(self, time.time_ns(), cfg["lockstep_wait_s"],
                                   max(1, int(round(cfg["clock_period_s"] / self.dt_s))))
            else:
                wait = cfg["first_answer_wait_s"] if cfg["require_controller"] else 0.0
                drive.run_realtime(self, self.get_clock().now().nanoseconds,
                                   cfg["command_grace_s"], wait)
        self._finish()

    # ---------------------------------------------------------------- the port
    def wait_command(self, timeout_s: float) -> None:
        self.waiter.wait(timeout_s)

    def log(self, text: str, warn: bool = False) -> None:
        (self.get_logger().warning if warn else self.get_logger().info)(text)

    def flush_readers(self) -> bool:
        return bool(flush_publishers(self._sample_pubs(), timeout_s=LOCKSTEP_FLUSH_S))

    def publish_clock(self, k: int) -> None:
        clk = self.clock_msg
        clk.clock.sec, clk.clock.nanosec = self.drive.stamp(k)
        self.pub_clock.publish(clk)

    def publish_sensors(self, k: int, a: float, af: float, tyre_dyn: float) -> None:
        sec, nsec = self.drive.stamp(k)
        self.pub_imu.publish(self.imu_cdr.encode(sec, nsec, a))
        self.pub_floor.publish(self.floor_cdr.encode(sec, nsec, af))
        self.pub_tyre.publish(self.tyre_cdr.encode(sec, nsec, tyre_dyn))

    def publish_state(self, k: int, x: np.ndarray, tyre_dyn: float) -> None:
        sec, nsec = self.drive.stamp(k)
        self.pub_state.publish(self.state_cdr.encode(sec, nsec, x[Z1], x[Z2], x[Z3], x[Z1D],
                                                     x[Z2D], x[Z3D], x[FA], 0.0, tyre_dyn))

    def publish_applied(self, k: int, u: float, why: int, age_steps: int) -> None:
        sec, nsec = self.drive.stamp(k)
        self.pub_applied.publish(self.applied_cdr.encode(sec, nsec, float(why),
                                                         float(age_steps), u))

    def report_fail_passive(self, age_steps: int) -> None:
        ms = age_steps * self.dt_s * 1e3
        self.diag.publish(ERROR, f"stale command: no fresh {TOPICS.command} for {ms:.1f} ms "
                          "(timeout), applying u = 0 (fail-passive)",
                          {"command_age_ms": ms, **self.counters})

    def _sample_pubs(self) -> list:
        return [self.pub_state, self.pub_imu, self.pub_applied, self.pub_floor, self.pub_tyre]

    # ---------------------------------------------------------------- status and end
    def _publish_diagnostics(self) -> None:
        d = self.drive
        values = dict(d.status_values(), lifecycle=self.lifecycle_state)
        stalled, waited_s = d.stall() if self.cfg["lockstep"] else ("", 0.0)
        if stalled == LOCKSTEP_WAIT_READERS:
            stalled += " of " + (", ".join(unacknowledged(self._sample_pubs())) or "-")
        if self.cfg["lockstep"]:   # always sent: a status keeps earlier values
            values.update(lockstep=True, lockstep_waiting_for=stalled,
                          lockstep_waiting_s=round(waited_s, 1) if stalled else 0.0)
        level, msg = plant_status(
            stranger=self.pin.error(TOPICS.command), actuator_on=d.actuator_on,
            lifecycle=self.lifecycle_state, stepping=self._thread.is_alive(),
            fail_passive=self.rules.fail_passive, stalled=stalled, waited_s=waited_s,
            started=d.k >= 0, counters=self.counters, command_topic=TOPICS.command)
        self.diag.publish(_LEVELS[level], msg, values)

    def _finish(self) -> None:
        d, d.running = self.drive, False
        if self.cfg["timing_file"] and d.rec_wake_ns.shape[0]:
            time.sleep(0.05)            # let the last commands arrive
            self.take_commands()
            d.save_timing(self.cfg["timing_file"])
        try:
            self._publish_diagnostics()
            # the recorder may lag behind: the drive's end must reach it before we exit
            late = flush_publishers(self._sample_pubs() + [self.diag.publisher])
            if late:
                self.get_logger().warning("not acknowledged by every reliable reader within "
                                          f"10 s: {', '.join(late)}")
        except Exception:           # noqa: BLE001  (the context may be gone at shutdown)
            pass
        if self._ending:
            self.get_logger().info("drive ended by cleanup")
            return
        mark_finished(self)    # run_node stops spinning and shuts down cleanly

    def on_exit(self) -> None:
        self.drive.running = False
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
        self.cmd_sub.destroy()


def main(args=None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

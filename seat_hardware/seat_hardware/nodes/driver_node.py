"""``seat_driver`` node: the real actuator driver. Replaces ``seat_sim`` behind the same topics.

It talks to the seat's embedded actuator controller (or its stand-in,
``python -m seat_hardware.emulator``) with the frame protocol of
:mod:`seat_hardware.protocol`, over UDP or a serial line, and offers the simulator's ROS
interface (docs/interfaces.md): /seat/imu, /seat/state, /bus/tyre_force (only when the device
sends the emulator's plant-state block), /diagnostics; it takes /seat/actuator_cmd.

The device is the clock: measurement k is published with stamp t0 + k dt, and a command
answers a state by its stamp, as with the simulator. Everything the link does -- bring-up,
which measurement is published, which command is sent, when to command passive (stale
commands, a lost or faulty link), the diagnostics -- is :class:`seat_hardware.session.HostSession`
(no ROS); this node holds its parameters, publishers and subscription and two threads
outside the executor: *rx* runs the session on the link, *tx* blocks on the command
subscription (rclpy wait set) and forwards each command the moment it arrives.
``lockstep`` (emulator ``--lockstep``): the node publishes /clock (the device's stamps) and
lets its reliable readers catch up every 250 samples. See docs/hardware.md.
"""
from __future__ import annotations

import threading
import time

from geometry_msgs.msg import Vector3Stamped
from rosgraph_msgs.msg import Clock

from seat_hardware.session import (HEARTBEAT_S, LOCKSTEP_FLUSH_EVERY, SESSION_PARAMS,
                                   HostSession)
from seat_hardware.transport import TransportError
from seat_common.interfaces import CLOCK_QOS, CONTROL_SUB, TOPICS
from seat_common.lifecycle import LIFECYCLE_PARAMS, ManagedNode
from seat_common.paramspec import RT_PARAMS
from seat_common.node import (LOCKSTEP_CLOCK_PARAM, LOCKSTEP_STALL_S, LOCKSTEP_WAIT_ANSWER,
                              LOCKSTEP_WAIT_DEVICE, LOCKSTEP_WAIT_READERS, ERROR, Diagnostics,
                              StartupError, apply_rt_params, apply_rt_settings,
                              declare_params, flush_publishers, mark_finished, qos_profile,
                              run_node, unacknowledged)
from seat_common.cdr import CdrError, read_vector3_stamped
from seat_common.gid_take import GidSubscription, watch_publishers
from seat_common.polling import SubscriptionWaiter
from seat_hardware.nodes.samples import SamplePublishers

__all__ = ["DriverNode", "DRIVER_PARAMS", "RAW_TOPICS", "main"]

#: Topics with what a real seat measures beyond /seat/imu: the floor accelerometer (always,
#: as the simulator) and the stroke sensor (when the device sends no plant state, or with
#: ``publish_raw``).
RAW_TOPICS = {"stroke": TOPICS.stroke, "floor_imu": TOPICS.floor_imu}
DRIVER_PARAMS = SESSION_PARAMS + (LOCKSTEP_CLOCK_PARAM,) + RT_PARAMS + LIFECYCLE_PARAMS

_WAITS = {"readers": LOCKSTEP_WAIT_READERS, "answer": LOCKSTEP_WAIT_ANSWER,
          "device": LOCKSTEP_WAIT_DEVICE}


class DriverNode(ManagedNode):
    """The ``seat_driver`` node (see the module docstring and docs/hardware.md), a managed
    node: ``configure`` opens the link and finds the device (no HOST_READY yet); ``activate``
    says HOST_READY once the graph is complete; ``deactivate`` commands passive (u = 0) from
    the next sample on, every later step recorded ``inactive``; ``cleanup`` commands passive,
    withdraws HOST_READY and closes the link. With ``autostart`` (the default for a node
    started by hand) the link opens at construction, so a link that cannot be opened is a
    start-up error.

    Raises
    ------
    StartupError
        A bad parameter, or (autostart) a link that cannot be opened (one line, before
        anything is published; ``run_node`` prints it as ``ERROR:`` and exits 2).
    """

    def __init__(self) -> None:
        super().__init__("seat_driver")
        cfg = declare_params(self, DRIVER_PARAMS)
        self.cfg = cfg
        self.s = HostSession(cfg, self)     # ValueError: a bad parameter (one line)
        if cfg["autostart"]:
            self._open_link()
        self.out = SamplePublishers(self, cfg["frame_id"], cfg["accel_noise_std"],
                                    cfg["publish_raw"])
        self.pub_clock = None
        if cfg["lockstep"]:
            self.pub_clock = self.create_publisher(Clock, "/clock", qos_profile(CLOCK_QOS))
            self.clock_msg = Clock()
        self.clock_every = max(1, int(round(cfg["clock_period_s"] / self.s.dt_s)))
        self.diag = Diagnostics(self)
        self.cmd_sub = GidSubscription(self, Vector3Stamped, TOPICS.command,
                                       qos_profile(CONTROL_SUB))     # with the sender's GID
        self.create_timer(0.1, self._check_command_publishers)
        self._running = True          # the node's life (on_exit ends it)
        self._link_up = False         # the link's threads run (configure .. cleanup)
        self._ending = False          # a cleanup is closing the link: the node stays up
        self._closed = False
        self.create_timer(1.0, self._publish_diagnostics)
        self._rx = self._tx = None
        self.get_logger().info(
            f"driver for {self.s.link_name()}: dt={self.s.dt_s * 1e3:g} ms, command timeout "
            f"{self.s.timeout_steps} samples, link timeout {cfg['link_timeout_s'] * 1e3:g} ms, "
            f"force limit {cfg['force_limit_n']:g} N")

    # ------------------------------------------------------------------ lifecycle
    def _open_link(self) -> None:
        try:
            self.s.open()
        except TransportError as exc:
            raise StartupError(f"seat_driver: {exc}") from None

    def on_spin_start(self) -> None:
        self.autostart()

    def configure_node(self) -> None:
        """Open the link (refused, with the reason, if it cannot be opened) and start its
        threads: they find the device, which waits for HOST_READY."""
        self._open_link()
        self._ending = False
        self._link_up = True
        self._rx = threading.Thread(target=self._rx_loop, name="seat_driver_rx", daemon=True)
        self._tx = threading.Thread(target=self._tx_loop, name="seat_driver_tx", daemon=True)
        self._rx.start()
        self._tx.start()

    def activate_node(self) -> None:
        self.s.active_since = time.monotonic()
        self.s.active = True

    def deactivate_node(self) -> None:
        self.s.deactivate()

    def cleanup_node(self) -> None:
        """Command passive, withdraw HOST_READY, close the link (the node stays up)."""
        self._ending = True
        self._link_up = False
        self._join(15.0)                 # the rx thread's last flush waits at most 10 s
        self.s.go_passive()
        self.s.close()

    def _join(self, timeout_s: float) -> None:
        for t in (self._rx, self._tx):
            if t is not None and t.is_alive() and threading.current_thread() is not t:
                t.join(timeout=timeout_s)

    # ------------------------------------------------------------------ the session's port
    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def info(self, msg: str) -> None:
        self.get_logger().info(msg)

    def warn(self, msg: str) -> None:
        self.get_logger().warn(msg)

    def error(self, msg: str) -> None:
        self.get_logger().error(msg)

    def report(self, level: int, msg: str) -> None:
        self.diag.publish(level, msg, self.s.values())

    def graph_ready(self) -> bool:
        cfg = self.cfg
        n_state = self.out.state.get_subscription_count()
        ctrl_ok = (not cfg["require_controller"]) or (       # the controller is pinned
            self.s.pin.gid is not None and n_state > 0)
        n = cfg["min_subscribers"]
        return ctrl_ok and n_state >= n and self.out.imu.get_subscription_count() >= n

    def device_found(self, emulated: bool) -> None:
        self.out.device_found(emulated)

    def flush_readers(self, timeout_s: float) -> bool:
        return bool(flush_publishers(self.out.publishers(), timeout_s=timeout_s))

    def publish_sample(self, k: int, stamp_ns: int, m) -> None:
        self.out.sample(stamp_ns, m)
        n = self.s.c["published"]
        if self.pub_clock is not None and (       # lockstep: simulated time is the device's
                n % self.clock_every == 0 or n % LOCKSTEP_FLUSH_EVERY == 0
                or (self.s.max_steps and k >= self.s.max_steps)):
            clk = self.clock_msg
            clk.clock.sec, clk.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
            self.pub_clock.publish(clk)

    def publish_applied(self, stamp_ns: int, why: int, age: int, u: float) -> None:
        self.out.applied(stamp_ns, why, age, u)

    # ------------------------------------------------------------------ threads
    def _link_running(self) -> bool:
        return self._running and self._link_up

    def _rx_loop(self) -> None:
        try:
            applied = apply_rt_params(self, self.cfg, threading.get_native_id())
            if applied:
                self.get_logger().info("real-time settings (rx): " + ", ".join(applied))
            self.s.run(self._link_running)
        except Exception as exc:   # never leave a half-dead driver behind: say it, exit 1
            self.get_logger().error(f"rx thread failed: {type(exc).__name__}: {exc}")
            self.s.exit_code = 1
        self._finish()

    def _tx_loop(self) -> None:
        apply_rt_settings(self, self.cfg["rt_priority"], -1, False, threading.get_native_id())
        waiter = SubscriptionWaiter(self, [self.cmd_sub])
        take, admit = self.cmd_sub.take, self.s.pin.admit
        s = self.s
        next_hb = 0.0
        while self._running and self._link_up and self.context.ok():
            if waiter.wait(0.01):
                best = None
                while True:
                    r = take()
                    if r is None:
                        break
                    if not admit(r[2]):
                        s.rules.refuse_stranger()     # never forwarded (docs/safety.md)
                        continue
                    try:
                        sec, nsec, frame, notice, _y, u = read_vector3_stamped(r[0])
                    except CdrError:
                        sec, nsec, frame, notice, u = 0, 0, "", 0.0, 0.0   # not this frame
                    v = s.offer(sec * 1_000_000_000 + nsec, frame, notice, u, r[1])
                    if v is not None:
                        best = v
                if best is not None:
                    s.forward(*best)
            now = time.monotonic()
            if now >= next_hb:
                s.heartbeat()
                next_hb = now + HEARTBEAT_S

    # ------------------------------------------------------------------ diagnostics
    def _check_command_publishers(self) -> None:
        """Pin the controller; a stranger on the command topic: an ERROR naming it."""
        if watch_publishers(self, self.s.pin, TOPICS.command) == "stranger":
            self.s.c["cmd_conflicts"] += 1
            self.report(ERROR, self.s.pin.error(TOPICS.command))

    def _publish_diagnostics(self) -> None:
        if self._closed:
            return
        s = self.s
        v = s.values(latency=True)
        v["lifecycle"] = self.lifecycle_state
        stalled, waited_s = "", 0.0
        if self.pub_clock is not None:
            # lockstep: what a stalled loop waits for (always sent: a status keeps the
            # values it does not carry)
            what, since = s.lockstep_wait()
            waited_s = time.monotonic() - since if since else 0.0
            stalled = _WAITS[what] if what and waited_s >= LOCKSTEP_STALL_S else ""
            if what == "readers" and stalled:
                stalled += " of " + (", ".join(unacknowledged(self.out.publishers())) or "-")
            v.update(lockstep=True, lockstep_waiting_for=stalled,
                     lockstep_waiting_s=round(waited_s, 1) if stalled else 0.0)
        level, msg = s.health(self.lifecycle_state, stalled, waited_s)
        self.diag.publish(level, msg, v)

    # ------------------------------------------------------------------ shutdown
    def _finish(self) -> None:
        """The rx thread's end: passive, the last samples flushed; the node ends too unless
        a cleanup is closing the link."""
        self._link_up = False
        if not self._ending:
            self._running = False
        self.s.go_passive()
        # the end of the drive must reach the recorder before this process exits
        flush_publishers(self.out.publishers(), timeout_s=10.0)
        try:
            self._publish_diagnostics()
        except Exception:
            pass
        if self._ending:
            self.get_logger().info("link closed by cleanup")
            return
        mark_finished(self)    # run_node stops spinning and shuts down cleanly

    def on_exit(self) -> None:
        self._running = False
        self._join(1.0)
        self.s.go_passive()
        try:
            self._publish_diagnostics()
        except Exception:
            pass
        self._closed = True
        if self.s.link is not None:
            self.s.link.close()
        self.cmd_sub.destroy()

    @property
    def exit_code(self) -> int:
        return self.s.exit_code


def main(args=None) -> int:
    """Run the node until SIGINT/SIGTERM or the end of the drive; return the exit code."""
    return run_node(DriverNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

"""``seat_driver`` node: the real actuator driver. Replaces ``seat_sim`` behind the same topics.

It talks to the seat's embedded actuator controller (or its stand-in,
``python -m seat_hardware.emulator``) with the frame protocol of
:mod:`seat_hardware.protocol`, over UDP or a serial line, and offers the simulator's ROS
interface (docs/interfaces.md): /seat/imu, /seat/state, /bus/tyre_force (only when the device
sends the emulator's plant-state block), /diagnostics; it takes /seat/actuator_cmd.

The device is the clock. Each measurement frame carries the device's sample counter k; the
node publishes it with stamp t0 + k dt (t0 fixed at the first sample), so a command answers
a state by its stamp exactly as with the simulator. Commands are matched, counted and
clamped with the simulator's rules, converted to a force setpoint F = k_a u (limited to
``force_limit_n``) and sent at once in a command frame that names the sample k it answers.

Two threads, both outside the executor: the *rx* thread blocks on the link and publishes
each measurement; the *tx* thread blocks on the command subscription (rclpy wait set) and
sends each command the moment it arrives. Safety is layered: the node commands passive
(u = 0) when commands go stale (``command_timeout_s``), when the link is lost
(``link_timeout_s``) and when the link is faulty (lost, corrupt or reordered frames over
``link_error_limit`` of the last ``link_window_frames``); the device's own watchdog applies
u = 0 when command frames stop, whatever happens to this node. See docs/hardware.md.

``lockstep`` (with the emulator's ``--lockstep``; ``seatstack run --plant driver
--lockstep``): the device waits for each answer, so device time runs as fast as the loop
answers. The node then publishes /clock (the stamp of a sample, every ``clock_period_s`` of
device time and before it waits for its readers, for the nodes on ``use_sim_time``),
reports what the drive waits for once a wait lasts (the controller's answer, the device's
next sample, its readers; ``lockstep_waiting_for`` in /diagnostics), waits every 250
samples for its reliable readers to catch up (so a slow recorder loses nothing), and does
not count the device's silence as a lost link while an answer from this host is
outstanding (the device is waiting on it), nor, once it has the answer, for the first 5 s
(a loaded machine may not let it step sooner).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from seat_hardware.protocol import (CMD_PASSIVE, Command, CommandMode, Fault, Flag,
                                        FrameType, SequenceTracker, SeqEvent, Status, pack)
from seat_hardware.transport import (DEFAULT_PORT, LinkStats, SerialTransport,
                                     TransportError, UdpTransport)
from seat_common.interfaces import (APPLIED_FRESH, APPLIED_HELD, APPLIED_INACTIVE,
                                 APPLIED_PASSIVE,
                                 CLOCK_QOS, CMD_NOTICE_PASSIVE, COMMAND_TIMEOUT_S, CONTROL_SUB,
                                 FRAME_BODY, FRAME_SEAT, RECORDED_PUB, STATE_JOINTS, TOPICS)
from seat_sim.device import CommandRules, sample_of_stamp
from seat_sim.params import TABLE1
from seat_common.lifecycle import LIFECYCLE_PARAMS, ManagedNode
from seat_common.paramspec import RT_PARAMS, ParamSpec

from seat_common.node import (ERROR, LOCKSTEP_CLOCK_PARAM, LOCKSTEP_FLUSH_STEPS,
                     LOCKSTEP_STALL_S, LOCKSTEP_WAIT_ANSWER, LOCKSTEP_WAIT_DEVICE,
                     LOCKSTEP_WAIT_READERS, OK, WARN, Diagnostics,
                     StartupError, apply_rt_params, apply_rt_settings, declare_params,
                     flush_publishers, mark_finished, qos_profile, run_node,
                     unacknowledged)
from seat_common.polling import PolledSubscription, SubscriptionWaiter
from seat_common.loop import LatencyRing, freeze_gc
from seat_common.messages import imu_message

__all__ = ["DriverNode", "DRIVER_PARAMS", "RAW_TOPICS", "main"]

#: Topics with what a real seat measures beyond /seat/imu: the floor accelerometer (always,
#: as the simulator) and the stroke sensor (when the device sends no plant state, or with
#: ``publish_raw``).
RAW_TOPICS = {"stroke": TOPICS.stroke, "floor_imu": TOPICS.floor_imu}

DRIVER_PARAMS = (
    ParamSpec("transport", "udp", "link to the actuator controller", choices=("udp", "serial")),
    ParamSpec("host", "127.0.0.1", "udp: the actuator controller's address"),
    ParamSpec("port", DEFAULT_PORT, "udp: the actuator controller's port", "", lo=1,
              hi=65535),
    ParamSpec("local_port", 0, "udp: local port to bind (0 = any free port)", "", lo=0,
              hi=65535),
    ParamSpec("device", "", "serial: tty device (/dev/ttyUSB0, /dev/ttyACM0, a pty)"),
    ParamSpec("baud", 0, "serial: line speed (0 = leave as is: pty, USB CDC-ACM)", "baud",
              lo=0, hi=4000000),
    ParamSpec("rate_hz", 1000.0, "the controller's sample rate (checked against its status)",
              "Hz", lo=10.0, hi=10000.0),
    ParamSpec("command_timeout_s", COMMAND_TIMEOUT_S,
              "no fresh command for this long: command passive (u = 0) and report ERROR",
              "s", lo=0.0005, hi=1.0),
    ParamSpec("link_timeout_s", 0.05,
              "no measurement for this long: link lost, report ERROR, command passive", "s",
              lo=0.002, hi=10.0),
    ParamSpec("link_window_frames", 200, "frames in the link-quality window", "", lo=10,
              hi=100000),
    ParamSpec("link_error_limit", 0.05,
              "link fault (command passive) above this fraction of lost, corrupt or "
              "reordered frames in the window", "", lo=0.0, lo_open=True, hi=1.0),
    ParamSpec("ka", TABLE1.ka, "actuator steady-state gain: force per unit command",
              "N per control unit", lo=0.0, lo_open=True),
    ParamSpec("force_limit_n", TABLE1.ka, "largest force setpoint sent (lower it for "
              "bring-up)", "N", lo=0.0, lo_open=True),
    ParamSpec("command_mode", "force", "what command frames carry",
              choices=("force", "normalized")),
    ParamSpec("duration_s", 0.0, "stop after this much device time (0 = until the device "
              "ends the drive, or stopped)", "s", lo=0.0),
    ParamSpec("accel_noise_std", 0.0, "accelerometer noise standard deviation (reported as "
              "the IMU covariance)", "m/s^2", lo=0.0, hi=10.0),
    ParamSpec("frame_id", FRAME_SEAT, "frame of /seat/imu and /seat/state"),
    ParamSpec("wait_for_graph_s", 30.0,
              "wait this long for the actuator controller and the graph before starting", "s",
              lo=0.0),
    ParamSpec("require_controller", True,
              "start only once a command publisher and a state subscriber exist"),
    ParamSpec("min_subscribers", 1,
              "start only once /seat/state and /seat/imu each have this many subscribers",
              "", lo=0, hi=100),
    ParamSpec("lockstep", False,
              "the device steps only once it has the answer (emulator --lockstep): publish "
              "/clock, let the reliable readers catch up every 250 samples, and do not "
              "count the device's silence as a lost link while an answer is outstanding"),
    LOCKSTEP_CLOCK_PARAM,
    ParamSpec("publish_raw", False,
              "also publish the measured stroke (seat/stroke) when the device sends its plant "
              "state (without it, seat/stroke is published exactly when it does not)"),
) + RT_PARAMS + LIFECYCLE_PARAMS

_LAT_RING = 1 << 14
_HEARTBEAT_S = 0.1
_LOCKSTEP_FLUSH_S = 20.0  # lockstep: longest wait for the readers to catch up [s]
_LOCKSTEP_LINK_S = 5.0    # lockstep: device silence after an answer that is a lost link [s]
_RESTART_BACK = 1000     # a sample counter this far back: the device restarted
_NAN3 = [math.nan, math.nan, math.nan]
_OK_FRAME, _BAD_FRAME, _LOST_FRAME, _LATE_FRAME = 0, 1, 2, 3


class DriverNode(ManagedNode):
    """The ``seat_driver`` node (see the module docstring and docs/hardware.md), a managed
    node: ``configure`` opens the link and finds the device (no HOST_READY yet); ``activate``
    says HOST_READY once the graph is complete (the device starts, or resumes, taking this
    host's commands); ``deactivate`` commands passive (u = 0) from the next sample on, with
    every later step recorded ``inactive``; ``cleanup`` commands passive, withdraws
    HOST_READY and closes the link. With ``autostart`` (the default for a node started by
    hand) the link opens at construction, so a link that cannot be opened is a start-up error.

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
        if cfg["transport"] == "serial" and not cfg["device"]:
            raise StartupError("seat_driver: parameter device must name the serial device "
                               "(e.g. /dev/ttyUSB0) with transport serial")
        if cfg["force_limit_n"] > cfg["ka"]:
            raise StartupError(f"seat_driver: parameter force_limit_n must be <= ka "
                               f"({cfg['ka']:g} N, the force at u = 1), got "
                               f"{cfg['force_limit_n']!r}")
        self.dt_s = 1.0 / cfg["rate_hz"]
        self.dt_ns = int(round(1e9 * self.dt_s))
        self.timeout_steps = max(1, int(round(cfg["command_timeout_s"] / self.dt_s)))
        self.max_steps = int(round(cfg["duration_s"] / self.dt_s)) if cfg["duration_s"] else 0
        self.link = None
        if cfg["autostart"]:
            self._open_link()

        self.pub_imu = self.create_publisher(Imu, TOPICS.imu, qos_profile(RECORDED_PUB))
        self.pub_state = self.create_publisher(JointState, TOPICS.state, qos_profile(RECORDED_PUB))
        self.pub_tyre = None          # created once the device says it sends the plant state
        self.pub_floor = self.create_publisher(Imu, TOPICS.floor_imu, qos_profile(RECORDED_PUB))
        self.pub_stroke = None        # publish_raw, or created when the device has no state
        self.pub_applied = self.create_publisher(Vector3Stamped, TOPICS.applied,
                                                 qos_profile(RECORDED_PUB))
        self.applied_msg = Vector3Stamped()
        self.applied_msg.header.frame_id = cfg["frame_id"]
        if cfg["publish_raw"]:
            self.pub_stroke = self.create_publisher(JointState, TOPICS.stroke,
                                                    qos_profile(RECORDED_PUB))
        self.pub_clock = None
        if cfg["lockstep"]:
            self.pub_clock = self.create_publisher(Clock, "/clock", qos_profile(CLOCK_QOS))
            self.clock_msg = Clock()
        self.clock_every = max(1, int(round(cfg["clock_period_s"] / self.dt_s)))
        self.flushing = 0.0       # lockstep: time.monotonic() the readers' wait began, or 0
        self.diag = Diagnostics(self)
        self.cmd_sub = PolledSubscription(self, Vector3Stamped, TOPICS.command,
                                          qos_profile(CONTROL_SUB))
        self.state_msg = JointState()
        self.state_msg.header.frame_id = cfg["frame_id"]
        self.state_msg.name = list(STATE_JOINTS)
        self.imu_msg = imu_message(cfg["frame_id"], cfg["accel_noise_std"])
        self.floor_msg = imu_message(FRAME_BODY, cfg["accel_noise_std"])
        self.stroke_msg = JointState()
        self.stroke_msg.header.frame_id = FRAME_BODY
        self.stroke_msg.name = ["seat_stroke"]
        self.tyre_msg = WrenchStamped()
        self.tyre_msg.header.frame_id = "wheel"

        self._tx_seq = 0
        self._tx_lock = threading.Lock()
        W = cfg["link_window_frames"]
        self._win = bytearray(W)          # per frame: _OK/_BAD/_LOST/_LATE_FRAME
        self._win_i = 0
        self._win_bad = 0
        self.fault_on = max(1, int(math.ceil(cfg["link_error_limit"] * W)))
        self.fault_off = self.fault_on // 2
        # the device rules' command acceptance (seat_sim.device): the newest accepted ROS
        # command answers sample rules.j; the device itself arbitrates what it applies
        self.rules = CommandRules(self.timeout_steps, window=_LAT_RING)
        self._pub_wall = np.zeros(_LAT_RING, dtype=np.int64)
        self.latency = LatencyRing(_LAT_RING)
        self._reset_link_state()
        self.c = dict(published=0, measurements=0, stale_samples=0, sample_gaps=0,
                      device_restarts=0, unexpected_frames=0, cmd_received=0,
                      cmd_frame=0, cmd_sent=0,
                      cmd_withheld=0, force_limited=0, passive_sent=0, heartbeats=0,
                      stale_events=0, link_fault_events=0, link_lost_events=0,
                      hw_watchdog_events=0, hw_fault_events=0, lost_contact_steps=0,
                      lockstep_flush_timeouts=0, cmd_inactive=0)
        self.exit_code = 0
        self.finished = False
        self._done = False
        self._running = True          # the node's life (on_exit ends it)
        self._link_up = False         # the link's threads run (configure .. cleanup)
        self._ending = False          # a cleanup is closing the link: the node stays up
        self.active = False           # lifecycle: HOST_READY and commands only while active
        self._active_since = 0.0      # monotonic time of the activation [s]
        self._closed = False
        self.create_timer(1.0, self._publish_diagnostics)
        self._rx = self._tx = None
        self.get_logger().info(
            f"driver for {self._link_name()}: dt={self.dt_s * 1e3:g} ms, command timeout "
            f"{self.timeout_steps} samples, link timeout {cfg['link_timeout_s'] * 1e3:g} ms, "
            f"force limit {cfg['force_limit_n']:g} N")

    # ------------------------------------------------------------------ lifecycle
    def _link_name(self) -> str:
        cfg = self.cfg
        return (self.link.describe() if self.link is not None else
                f"udp {cfg['host']}:{cfg['port']}" if cfg["transport"] == "udp"
                else f"serial {cfg['device']}")

    def _open_link(self) -> None:
        cfg = self.cfg
        try:
            if cfg["transport"] == "udp":
                local = "127.0.0.1" if cfg["host"] in ("127.0.0.1", "localhost") else ""
                self.link = UdpTransport((local, cfg["local_port"]), (cfg["host"], cfg["port"]))
            else:
                self.link = SerialTransport(cfg["device"], baud=cfg["baud"])
        except TransportError as exc:
            raise StartupError(f"seat_driver: {exc}") from None

    def _reset_link_state(self) -> None:
        """What this host knows of the device and of the drive: nothing (a new link)."""
        self.seq = SequenceTracker()
        self._errors_seen = 0
        self._stamp0_ns = 0
        self._k = -1              # newest published sample
        self.dev: Status | None = None
        self.dev_flags = 0
        self.dev_faults = 0
        self._faults_reported = 0
        self.ready = False
        self.stale = False
        self.link_lost = False
        self.link_fault = False
        self.hw_watchdog = False
        self.last_meas = 0.0
        self._next_passive = 0.0

    def on_spin_start(self) -> None:
        self.autostart()

    def configure_node(self) -> None:
        """Open the link (refused, with the reason, if it cannot be opened) and start its
        threads: they find the device, which waits for HOST_READY."""
        if self.link is None:
            self._open_link()
        self._ending = False
        self._link_up = True
        self._rx = threading.Thread(target=self._rx_loop, name="seat_driver_rx", daemon=True)
        self._tx = threading.Thread(target=self._tx_loop, name="seat_driver_tx", daemon=True)
        self._rx.start()
        self._tx.start()

    def activate_node(self) -> None:
        self._active_since = time.monotonic()
        self.active = True

    def deactivate_node(self) -> None:
        self.active = False           # from here on every sample is answered passive
        if self._k >= 0:
            self._send_passive(self._k)

    def cleanup_node(self) -> None:
        """Command passive, withdraw HOST_READY, close the link (the node stays up)."""
        self._ending = True
        self._link_up = False
        for t in (self._rx, self._tx):
            if t is not None and t.is_alive() and threading.current_thread() is not t:
                t.join(timeout=15.0)     # the rx thread's last flush waits at most 10 s
        self._go_passive()
        if self.link is not None:
            self.link.close()
            self.link = None
        self._reset_link_state()

    # ------------------------------------------------------------------ link out
    def _send(self, payload) -> bool:
        with self._tx_lock:
            s = self._tx_seq
            self._tx_seq = (s + 1) & 0xFFFF
            return self.link.send(pack(payload, s, time.monotonic_ns()))

    def _send_passive(self, k: int) -> None:
        self._send(Command(max(k, 0), CommandMode.FORCE_N, 0.0, CMD_PASSIVE))
        self.c["passive_sent"] += 1

    def _send_heartbeat(self) -> None:
        st = self.link.stats
        self._send(Status(max(self._k, 0), self.dt_ns, int(Flag.HOST_READY) if self.ready
                          and self._running else 0, 0, 0, st.frames, st.frames_tx,
                          st.crc_errors, st.bad_frames + st.version_errors, self.seq.lost,
                          self.seq.reordered, self.c["cmd_sent"], 0, 0,
                          self.c["force_limited"], 0, self.rules.counters["cmd_foreign"]))
        self.c["heartbeats"] += 1

    # ------------------------------------------------------------------ link quality
    def _win_push(self, code: int, n: int = 1) -> None:
        win, W = self._win, len(self._win)
        for _ in range(min(n, W)):
            i = self._win_i
            old = win[i]
            win[i] = code
            self._win_bad += (code != 0) - (old != 0)
            self._win_i = (i + 1) % W

    def _window_text(self) -> str:
        w = self._win
        return (f"{w.count(_BAD_FRAME)} corrupt (CRC/format), {w.count(_LOST_FRAME)} lost, "
                f"{w.count(_LATE_FRAME)} reordered of the last {len(w)} frames")

    # ------------------------------------------------------------------ rx thread
    def _rx_loop(self) -> None:
        try:
            self._rx_run()
        except Exception as exc:   # never leave a half-dead driver behind: say it, exit 1
            self.get_logger().error(f"rx thread failed: {type(exc).__name__}: {exc}")
            self.exit_code = 1
            self._finish()

    def _rx_run(self) -> None:
        cfg = self.cfg
        applied = apply_rt_params(self, cfg, threading.get_native_id())
        if applied:
            self.get_logger().info("real-time settings (rx): " + ", ".join(applied))
        if not self._handshake():
            self._finish()
            return
        if cfg["freeze_gc"]:
            freeze_gc()
        while self._running and self._link_up and not self._done:
            self._receive(0.005)
            self._check_link(time.monotonic())
        self._finish()

    def _receive(self, timeout_s: float) -> None:
        frames = self.link.recv(timeout_s)
        now = time.monotonic()
        errors = self.link.stats.errors
        if errors != self._errors_seen:
            self._win_push(_BAD_FRAME, errors - self._errors_seen)
            self._errors_seen = errors
        for f in frames:
            ev, n = self.seq.update(f.seq)
            if ev is SeqEvent.GAP:
                self._win_push(_LOST_FRAME, n)
            elif ev is SeqEvent.LATE or ev is SeqEvent.DUPLICATE:
                self._win_push(_LATE_FRAME)
                continue             # older than what we have: never processed
            self._win_push(_OK_FRAME)
            if f.type is FrameType.MEASUREMENT:
                self._on_measurement(f.payload, now)
            elif f.type is FrameType.STATUS:
                self._on_status(f.payload)
            else:
                self.c["unexpected_frames"] += 1

    def _graph_ready(self) -> bool:
        cfg = self.cfg
        ctrl_ok = (not cfg["require_controller"]) or (
            self.count_publishers(TOPICS.command) > 0
            and self.pub_state.get_subscription_count() > 0)
        n = cfg["min_subscribers"]
        return ctrl_ok and self.pub_state.get_subscription_count() >= n \
            and self.pub_imu.get_subscription_count() >= n

    def _handshake(self) -> bool:
        """Find the device (its status frames answer our heartbeats), wait for the
        activation and the graph, then say HOST_READY; True once the first measurement is
        published. ``wait_for_graph_s`` counts from the activation."""
        settle = None
        while self._running and self._link_up and not self._done:
            self._receive(0.02)
            if self._k >= 0:
                return True
            now = time.monotonic()
            if not self.active:
                settle = None
                continue
            limit = self._active_since + self.cfg["wait_for_graph_s"]
            if self.dev is not None and not self.ready and self._graph_ready():
                if settle is None:
                    settle = now + 0.2   # let the last discovery handshakes settle
                elif now >= settle:
                    self.ready = True
                    self._send_heartbeat()
                    self.get_logger().info(f"actuator on {self.link.describe()} ready; "
                                           "graph complete: stepping")
            if now > limit:
                what = (f"actuator controller on {self.link.describe()}" if self.dev is None
                        else f"controller on {TOPICS.command} and "
                             f"{self.cfg['min_subscribers']} subscriber(s) on {TOPICS.state} "
                             f"and {TOPICS.imu}" if not self.ready
                        else f"first measurement from {self.link.describe()}")
                self.get_logger().error(f"no {what} after {self.cfg['wait_for_graph_s']} s; "
                                        "exiting")
                self.diag.publish(ERROR, f"waiting for {what} timed out", self._values())
                self.exit_code = 3
                return False
        return False

    def _on_status(self, s: Status) -> None:
        first = self.dev is None
        self.dev = s
        if s.period_ns != self.dt_ns and not self._done:
            msg = (f"the actuator controller samples every {s.period_ns} ns, parameter "
                   f"rate_hz = {self.cfg['rate_hz']:g} expects {self.dt_ns} ns; exiting")
            self.get_logger().error(msg)
            self.diag.publish(ERROR, msg, self._values())
            self.exit_code = 2
            self._done = True
            return
        if s.flags & Flag.EMULATED and self.pub_tyre is None:
            self.pub_tyre = self.create_publisher(WrenchStamped, TOPICS.tyre,
                                                  qos_profile(RECORDED_PUB))
        if not s.flags & Flag.EMULATED and self.pub_stroke is None:
            # a real seat (no plant state): its stroke sensor is the estimator's input
            self.pub_stroke = self.create_publisher(JointState, TOPICS.stroke,
                                                    qos_profile(RECORDED_PUB))
        if first:
            self.get_logger().info(
                f"actuator controller found on {self.link.describe()}: flags "
                f"{_flag_names(s.flags)}, period {s.period_ns} ns")
        self._device_flags(s.flags, s.faults)
        if s.flags & Flag.DRIVE_COMPLETE and self.ready and not self._done:
            self.get_logger().info("the actuator controller reports the end of the drive")
            self._done = True

    def _device_flags(self, flags: int, faults: int) -> None:
        self.dev_flags, self.dev_faults = flags, faults
        wd = bool(flags & Flag.WATCHDOG)
        if wd and not self.hw_watchdog and self.ready:
            self.hw_watchdog = True
            self.c["hw_watchdog_events"] += 1
            self.diag.publish(ERROR, "hardware watchdog tripped: no fresh command frame, "
                              "actuator passive (u = 0)", self._values())
        elif not wd and self.hw_watchdog:
            self.hw_watchdog = False
        hard = faults & ~int(Fault.OVERRUN)
        if hard & ~self._faults_reported:
            self.c["hw_fault_events"] += 1
            self.diag.publish(ERROR, f"actuator fault: {_fault_names(hard)}", self._values())
        self._faults_reported = hard

    def _on_measurement(self, m, now: float) -> None:
        if not self.ready:
            return                       # the device runs from an earlier host: not yet
        c = self.c
        c["measurements"] += 1
        k = m.sample
        if self._k < 0:
            self._stamp0_ns = self.get_clock().now().nanoseconds - k * self.dt_ns
            self.rules.restart(k)
        elif k <= self._k:
            if self._k - k < _RESTART_BACK:
                c["stale_samples"] += 1  # older than the newest published: drop
                return
            c["device_restarts"] += 1    # keep the stamps increasing across a restart
            last = self._stamp0_ns + self._k * self.dt_ns
            self._stamp0_ns = max(self.get_clock().now().nanoseconds, last + self.dt_ns) \
                - k * self.dt_ns
            self.rules.restart(k)
        elif k > self._k + 1:
            c["sample_gaps"] += k - self._k - 1
        self._publish(k, m)
        if k - 1 >= self.rules.first:
            self._publish_applied(k - 1, m)
        self.last_meas = now
        self._device_flags(m.flags, m.faults)
        if m.flags & Flag.LOST_CONTACT:
            c["lost_contact_steps"] += 1
        if not self.active:
            self._send_passive(k)        # deactivated: u = 0 at the device's next step
        elif self.rules.age(k) >= self.timeout_steps:
            if not self.stale:
                self.stale = True
                c["stale_events"] += 1
                self.diag.publish(
                    ERROR, f"stale command: no fresh {TOPICS.command} for "
                    f"{self.rules.age(k) * self.dt_s * 1e3:.1f} ms (timeout), commanding "
                    "passive (u = 0)", self._values())
            self._send_passive(k)
        else:
            if self.stale:
                self.stale = False
            if self.link_fault:
                self._send_passive(k)
        if self.pub_clock is not None and self.c["published"] % LOCKSTEP_FLUSH_STEPS == 0:
            # (the device waits meanwhile, up to its --lockstep-wait-s of 30 s: keep below)
            self.flushing = time.monotonic()
            if flush_publishers(self._sample_pubs(), timeout_s=_LOCKSTEP_FLUSH_S):
                c["lockstep_flush_timeouts"] += 1
            self.flushing = 0.0
            self.last_meas = time.monotonic()    # the wait is this host's, not the link's
        if self.max_steps and k >= self.max_steps:
            self.get_logger().info(f"drive complete: sample {k}")
            self._done = True

    def _sample_pubs(self) -> list:
        return [p for p in (self.pub_state, self.pub_imu, self.pub_applied, self.pub_floor,
                            self.pub_tyre, self.pub_stroke) if p is not None]

    def _publish_applied(self, j: int, m) -> None:
        """/seat/applied for step j -> j+1 (stamp of sample j): the u the device reports it
        applied over that step (``applied_u``), and why: passive when the device says so
        (its watchdog, or a passive command), else fresh when the newest command this node
        sent answers sample j, else held. The age is j minus that command's sample."""
        msg = self.applied_msg
        sec, nsec = divmod(self._stamp0_ns + j * self.dt_ns, 1_000_000_000)
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = nsec
        ref = self.rules.j
        if not self.active:
            why = APPLIED_INACTIVE
        elif m.flags & (Flag.WATCHDOG | Flag.COMMANDED_PASSIVE) or not m.flags & Flag.ACTIVE:
            why = APPLIED_PASSIVE
        elif ref >= j:
            why = APPLIED_FRESH
        else:
            why = APPLIED_HELD
        v = msg.vector
        v.x = float(why)
        v.y = float(max(j - ref, 0) if ref >= self.rules.first else -1)
        v.z = float(m.applied_u)
        self.pub_applied.publish(msg)

    def _publish(self, k: int, m) -> None:
        """Sample k: the measurements first, /seat/state last, all with the same stamp (the
        simulator's order: a controller that wakes on the state finds the rest)."""
        self._k = k
        self._pub_wall[k % _LAT_RING] = time.time_ns()
        sec, nsec = divmod(self._stamp0_ns + k * self.dt_ns, 1_000_000_000)
        st = self.state_msg
        st.header.stamp.sec = sec
        st.header.stamp.nanosec = nsec
        imu = self.imu_msg
        imu.header.stamp = st.header.stamp
        imu.linear_acceleration.z = m.seat_accel_m_s2
        self.pub_imu.publish(imu)
        fm = self.floor_msg
        fm.header.stamp = st.header.stamp
        fm.linear_acceleration.z = m.body_accel_m_s2
        self.pub_floor.publish(fm)
        x = m.state
        if self.pub_stroke is not None:
            sm = self.stroke_msg
            sm.header.stamp = st.header.stamp
            sm.position = [m.stroke_m]
            sm.effort = [m.actuator_force_n]
            self.pub_stroke.publish(sm)
        if x is not None and self.pub_tyre is not None:
            ty = self.tyre_msg
            ty.header.stamp = st.header.stamp
            ty.wrench.force.z = m.tyre_dyn_n
            self.pub_tyre.publish(ty)
        if x is not None:
            st.position = [x[0], x[2], x[4]]
            st.velocity = [x[1], x[3], x[5]]
            st.effort = [x[6], 0.0, m.tyre_dyn_n]
        else:                            # real hardware: absolute positions not measured
            st.position = _NAN3
            st.velocity = _NAN3
            st.effort = [m.actuator_force_n, 0.0, math.nan]
        self.pub_state.publish(st)
        n = self.c["published"] = self.c["published"] + 1
        if self.pub_clock is not None and (       # lockstep: simulated time is the device's
                n % self.clock_every == 0 or n % LOCKSTEP_FLUSH_STEPS == 0
                or (self.max_steps and k >= self.max_steps)):
            clk = self.clock_msg
            clk.clock.sec, clk.clock.nanosec = sec, nsec
            self.pub_clock.publish(clk)

    def _check_link(self, now: float) -> None:
        if self._k >= 0:
            age = now - self.last_meas
            # lockstep: while the answer to the newest sample is outstanding, the device is
            # waiting on this host, so its silence is not a lost link; once it has the
            # answer, it steps on when the machine lets it, which on a loaded machine can take
            # longer than the real-time link timeout: the link counts as lost only after
            # _LOCKSTEP_LINK_S (a passive command sent earlier would reach the device as the
            # answer to its next sample)
            lockstep = self.pub_clock is not None
            waiting = lockstep and self.rules.j < self._k and not self.stale
            limit = max(self.cfg["link_timeout_s"], _LOCKSTEP_LINK_S) if lockstep \
                else self.cfg["link_timeout_s"]
            if age > limit and not waiting:
                if not self.link_lost:
                    self.link_lost = True
                    self.c["link_lost_events"] += 1
                    self.diag.publish(
                        ERROR, f"link lost: no measurement from {self.link.describe()} for "
                        f"{age * 1e3:.0f} ms; commanding passive (u = 0)", self._values())
                if now >= self._next_passive:
                    self._send_passive(self._k)
                    self._next_passive = now + 0.01
            elif self.link_lost:
                self.link_lost = False
                self.get_logger().info("link restored")
        if not self.link_fault and self._win_bad >= self.fault_on:
            self.link_fault = True
            self.c["link_fault_events"] += 1
            self.diag.publish(ERROR, f"link fault: {self._window_text()}; commanding passive "
                              "(u = 0)", self._values())
        elif self.link_fault and self._win_bad <= self.fault_off:
            self.link_fault = False
            self.get_logger().info("link quality restored")

    # ------------------------------------------------------------------ tx thread
    def _tx_loop(self) -> None:
        cfg = self.cfg
        apply_rt_settings(self, cfg["rt_priority"], -1, False, threading.get_native_id())
        waiter = SubscriptionWaiter(self, [self.cmd_sub])
        take = self.cmd_sub.take
        next_hb = 0.0
        while self._running and self._link_up and self.context.ok():
            if waiter.wait(0.01):
                best = None
                while True:
                    r = take()
                    if r is None:
                        break
                    v = self._on_command(r[0], r[1]["received_timestamp"])
                    if v is not None:
                        best = v
                if best is not None:
                    self._forward(*best)
            now = time.monotonic()
            if now >= next_hb:
                self._send_heartbeat()
                next_hb = now + _HEARTBEAT_S

    def _on_command(self, msg: Vector3Stamped, received_ns: int):
        """The simulator's rules: (sample, u) of an acceptable command, else None."""
        c = self.c
        c["cmd_received"] += 1
        if msg.vector.x == CMD_NOTICE_PASSIVE:
            c["cmd_notices"] = c.get("cmd_notices", 0) + 1   # not an answer (interfaces.py)
            return None
        if msg.header.frame_id != self.cfg["frame_id"]:
            c["cmd_frame"] += 1      # not a command for this seat's frame
            return None
        s = msg.header.stamp
        j = sample_of_stamp(s.sec * 1_000_000_000 + s.nanosec, self._stamp0_ns, self.dt_ns)
        if not self.rules.offer(j, msg.vector.z, self._k):
            return None                  # foreign, late or NaN: counted by the rules
        self.latency.add(received_ns - self._pub_wall[j % _LAT_RING])
        return j, self.rules.u

    def _forward(self, j: int, u: float) -> None:
        if not self.active:
            self.c["cmd_inactive"] += 1     # deactivated: the rx thread commands passive
            return
        if self.link_fault or self.link_lost or self._done:
            self.c["cmd_withheld"] += 1     # the rx thread commands passive meanwhile
            return
        f = self.cfg["ka"] * u
        lim = self.cfg["force_limit_n"]
        if f > lim or f < -lim:
            self.c["force_limited"] += 1
            f = lim if f > lim else -lim
        if self.cfg["command_mode"] == "force":
            cmd = Command(j, CommandMode.FORCE_N, f, 0)
        else:
            cmd = Command(j, CommandMode.NORMALIZED, f / self.cfg["ka"], 0)
        if self._send(cmd):
            self.c["cmd_sent"] += 1

    # ------------------------------------------------------------------ diagnostics
    def _values(self, latency: bool = False) -> dict:
        """Counters for /diagnostics (``latency``: add the percentiles; sorts 16k values)."""
        link = self.link
        st = link.stats if link is not None else LinkStats()
        q = self.seq
        v = dict(self.c)
        rc = self.rules.counters
        v.update(cmd_nan=rc["cmd_nan"], cmd_clamped=rc["cmd_clamped"],
                 cmd_foreign=rc["cmd_foreign"], cmd_late=rc["cmd_late"])
        v.update(frames_rx=st.frames, frames_tx=st.frames_tx, crc_errors=st.crc_errors,
                 version_errors=st.version_errors, bad_frames=st.bad_frames,
                 garbage_bytes=st.garbage_bytes, send_errors=st.send_errors,
                 recv_errors=st.recv_errors, seq_lost=q.lost, seq_reordered=q.reordered,
                 seq_duplicates=q.duplicates, seq_resyncs=q.resyncs,
                 link_window_bad=self._win_bad, link=self._link_name(),
                 last_link_error=st.last_error or "none")
        d = self.dev
        if d is not None:
            v.update(hw_flags=_flag_names(self.dev_flags), hw_faults=_fault_names(
                self.dev_faults), hw_watchdog_trips=d.watchdog_trips, hw_frames_rx=d.frames_rx,
                hw_crc_errors=d.crc_errors, hw_bad_frames=d.bad_frames,
                hw_seq_lost=d.seq_lost, hw_seq_reordered=d.seq_reordered,
                hw_cmd_fresh=d.cmd_fresh, hw_cmd_held=d.cmd_held,
                hw_passive_steps=d.passive_steps, hw_saturated=d.saturated,
                hw_overruns=d.overruns, hw_cmd_rejected=d.cmd_rejected)
        if latency:
            v.update(self.latency.percentiles_ms())
        v["sim_time_s"] = max(self._k, 0) * self.dt_s
        return v

    def _publish_diagnostics(self) -> None:
        if self._closed:
            return
        c = self.c
        v = self._values(latency=True)
        hard = self.dev_faults & ~int(Fault.OVERRUN)
        v["lifecycle"] = self.lifecycle_state
        stalled, waited_s = "", 0.0
        if self.pub_clock is not None:
            # lockstep: what a stalled loop waits for (always sent: a status keeps the
            # values it does not carry)
            since, what = self.flushing, LOCKSTEP_WAIT_READERS
            if not since and self._k >= 0 and not self._done:
                since = self.last_meas
                what = LOCKSTEP_WAIT_ANSWER if self.rules.j < self._k else LOCKSTEP_WAIT_DEVICE
            waited_s = time.monotonic() - since if since else 0.0
            stalled = what if waited_s >= LOCKSTEP_STALL_S else ""
            if stalled == LOCKSTEP_WAIT_READERS:
                stalled += " of " + (", ".join(unacknowledged(self._sample_pubs())) or "-")
            v.update(lockstep=True, lockstep_waiting_for=stalled,
                     lockstep_waiting_s=round(waited_s, 1) if stalled else 0.0)
        if self.exit_code:
            level, msg = ERROR, f"stopped with exit code {self.exit_code}"
        elif self.link is None:
            level, msg = WARN, f"lifecycle {self.lifecycle_state}: link closed"
        elif not self.active and self._k >= 0:
            level, msg = WARN, f"lifecycle {self.lifecycle_state}: commanding passive (u = 0)"
        elif self.link_lost:
            level, msg = ERROR, (f"link lost: no measurement from {self._link_name()}; "
                                 "commanding passive (u = 0)")
        elif self.link_fault:
            level, msg = ERROR, f"link fault: {self._window_text()}; commanding passive (u = 0)"
        elif hard:
            level, msg = ERROR, f"actuator fault: {_fault_names(hard)}"
        elif self.hw_watchdog:
            level, msg = ERROR, "hardware watchdog tripped: actuator passive (u = 0)"
        elif self.stale:
            level, msg = ERROR, (f"stale command: no fresh {TOPICS.command}; commanding "
                                 "passive (u = 0)")
        elif stalled:
            level = WARN if waited_s >= 5.0 else OK
            msg = f"lockstep: stalled {waited_s:.0f} s, waiting for {stalled}"
        elif self._k < 0:
            level, msg = WARN, (f"waiting for the actuator controller on "
                                f"{self._link_name()}" if self.dev is None else
                                "waiting for the controller and subscribers")
        elif (v["crc_errors"] or v["seq_lost"] or v["seq_reordered"] or v["cmd_nan"]
              or v["cmd_foreign"] or c["cmd_frame"] or v["bad_frames"]):
            level, msg = WARN, "running; link errors or bad commands counted"
        else:
            level, msg = OK, "running"
        self.diag.publish(level, msg, v)

    # ------------------------------------------------------------------ shutdown
    def _finish(self) -> None:
        """The rx thread's end: passive, the last samples flushed; the node ends too unless
        a cleanup is closing the link."""
        self._link_up = False
        if not self._ending:
            self._running = False
        self._go_passive()
        # the end of the drive must reach the recorder before this process exits
        flush_publishers(self._sample_pubs(), timeout_s=10.0)
        try:
            self._publish_diagnostics()
        except Exception:
            pass
        if self._ending:
            self.get_logger().info("link closed by cleanup")
            return
        mark_finished(self)    # run_node stops spinning and shuts down cleanly

    def _go_passive(self) -> None:
        """Tell the device to go passive and that this host is no longer ready."""
        self.ready = False
        if self.link is None:
            return
        try:
            self._send_passive(self._k)
            self._send_heartbeat()
        except Exception:
            pass

    def on_exit(self) -> None:
        self._running = False
        for t in (self._rx, self._tx):
            if t is not None and t.is_alive() and threading.current_thread() is not t:
                t.join(timeout=1.0)
        self._go_passive()
        try:
            self._publish_diagnostics()
        except Exception:
            pass
        self._closed = True
        if self.link is not None:
            self.link.close()
        self.cmd_sub.destroy()


def _flag_names(flags: int) -> str:
    return "|".join(f.name for f in Flag if flags & f) or "none"


def _fault_names(faults: int) -> str:
    return "|".join(f.name for f in Fault if faults & f) or "none"


def main(args=None) -> int:
    """Run the node until SIGINT/SIGTERM or the end of the drive; return the exit code."""
    return run_node(DriverNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

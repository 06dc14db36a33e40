"""The host's side of the actuator link, without ROS: what ``seat_driver`` does with frames.

:class:`HostSession` holds the link state machine of the driver node
(:mod:`seat_hardware.nodes.driver_node`) and every decision it takes on a frame:

* bring-up: heartbeats find the device; once the node is active and the graph complete,
  ``HOST_READY`` starts it (:meth:`HostSession.handshake`);
* each measurement: drop stale or reordered samples, fix the stamp of sample k
  (t0 + k dt, kept increasing across a device restart), hand it to the node to publish,
  then answer it: passive (u = 0) while inactive, on a stale command, or on a faulty link;
* each command from the graph: the simulator's acceptance rules (:class:`CommandRules`),
  force limiting, one command frame naming the sample it answers;
* supervision: the link-quality window (lost, corrupt or reordered frames), a lost link,
  the device's watchdog and fault bits, and the diagnostics level and message;
* protocol version 2 (:mod:`.secure`, the default): every frame it sends is sealed with the
  device's key, and a frame it receives is acted on only if authentic (else counted
  ``auth_failed``, and it touches nothing, not even the link-quality window) and fresh
  (else ``replayed``). ``insecure_link`` speaks version 1 (a warning at every start).

The node supplies the few things that need ROS through a *port* (any object with these
methods): ``publish_sample(k, stamp_ns, m)``, ``publish_applied(stamp_ns, why, age, u)``,
``report(level, message)`` (an immediate /diagnostics status), ``info(message)``,
``warn(message)``, ``error(message)``, ``device_found(emulated)`` (create the publishers the device's kind
needs), ``graph_ready()``, ``flush_readers(timeout_s) -> bool`` (lockstep: True if a reader
did not catch up) and ``now_ns()`` (the node clock [ns], for the stamps).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from seat_common.interfaces import (APPLIED_FOREIGN, APPLIED_FRESH, APPLIED_HELD,
                                    APPLIED_INACTIVE,
                                    APPLIED_PASSIVE, CMD_NOTICE_PASSIVE, COMMAND_TIMEOUT_S,
                                    FRAME_SEAT, TOPICS)
from seat_common.paramspec import ParamSpec
from seat_common.publisher_pin import PIN_PARAM, PublisherPin, parse_gid
from seat_common.loop import LatencyRing
from seat_sim.device import CommandRules, sample_of_stamp
from seat_sim.params import TABLE1

from .protocol import (CMD_PASSIVE, VERSION_V1, VERSION_V2, Command, CommandMode, Fault,
                       Flag, FrameType, SequenceTracker, SeqEvent, Status, pack)
from .secure import HOST, Auth, KeyRing, SecureLink
from .transport import DEFAULT_PORT, LinkStats, SerialTransport, UdpTransport

__all__ = ["HostSession", "SESSION_PARAMS", "LinkQuality", "open_host_link", "flag_names", "fault_names",
           "OK", "WARN", "ERROR", "LAT_RING", "HEARTBEAT_S", "LOCKSTEP_FLUSH_EVERY",
           "INSECURE_WARNING"]

#: diagnostic levels (diagnostic_msgs/DiagnosticStatus values)
OK, WARN, ERROR = 0, 1, 2
LAT_RING = 1 << 14        # samples whose publish time is kept (latency, command window)
HEARTBEAT_S = 0.1         # host heartbeat period [s]
LOCKSTEP_FLUSH_EVERY = 250  # lockstep: samples between two waits for the readers
_LOCKSTEP_FLUSH_S = 20.0  # lockstep: longest wait for the readers to catch up [s]
_LOCKSTEP_LINK_S = 5.0    # lockstep: device silence after an answer that is a lost link [s]
_RESTART_BACK = 1000      # a sample counter this far back: the device restarted
_OK_FRAME, _BAD_FRAME, _LOST_FRAME, _LATE_FRAME = 0, 1, 2, 3
INSECURE_WARNING = ("insecure link: protocol version 1, frames are not authenticated; anyone "
                    "who can reach the link can command the actuator and feed this host "
                    "measurements")

#: The link's parameters of the driver node (its ROS parameters; the node adds the
#: lockstep clock, real-time and lifecycle ones).
SESSION_PARAMS = (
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
    PIN_PARAM,
    ParamSpec("min_subscribers", 1,
              "start only once /seat/state and /seat/imu each have this many subscribers",
              "", lo=0, hi=100),
    ParamSpec("lockstep", False,
              "the device steps only once it has the answer (emulator --lockstep): publish "
              "/clock, let the reliable readers catch up every 250 samples, and do not "
              "count the device's silence as a lost link while an answer is outstanding"),
    ParamSpec("publish_raw", False,
              "also publish the measured stroke (seat/stroke) when the device sends its plant "
              "state (without it, seat/stroke is published exactly when it does not)"),
    ParamSpec("key_file", "", "protocol version 2: path of the device's key file (mode "
              "0600; `seatstack keygen PATH` makes one); required unless insecure_link"),
    ParamSpec("insecure_link", False, "speak protocol version 1: no authentication, anyone "
              "who reaches the link can command the actuator (a WARN at every start)"),
)


def flag_names(flags: int) -> str:
    """``ACTIVE|RUNNING`` ... of a flags word, or ``none``."""
    return "|".join(f.name for f in Flag if flags & f) or "none"


def fault_names(faults: int) -> str:
    """``OVERTRAVEL|DRIVE`` ... of a faults word, or ``none``."""
    return "|".join(f.name for f in Fault if faults & f) or "none"


def open_host_link(cfg: dict):
    """The host's transport from the driver's parameters (``transport``, ``host``, ``port``,
    ``local_port``, ``device``, ``baud``, ``insecure_link``). Raises
    :class:`~.transport.TransportError` (one line)."""
    v = (VERSION_V1,) if cfg["insecure_link"] else (VERSION_V2,)
    if cfg["transport"] == "udp":
        local = "127.0.0.1" if cfg["host"] in ("127.0.0.1", "localhost") else ""
        return UdpTransport((local, cfg["local_port"]), (cfg["host"], cfg["port"]),
                            versions=v)
    return SerialTransport(cfg["device"], baud=cfg["baud"], versions=v)


class LinkQuality:
    """The last ``frames`` frames, each good, corrupt, lost or reordered: a fault above
    ``limit`` of them, cleared at half that count."""

    def __init__(self, frames: int, limit: float) -> None:
        self._win = bytearray(int(frames))
        self._i = 0
        self.bad = 0
        self.fault_on = max(1, int(math.ceil(limit * frames)))
        self.fault_off = self.fault_on // 2

    def push(self, code: int, n: int = 1) -> None:
        win, W = self._win, len(self._win)
        for _ in range(min(n, W)):
            i = self._i
            old = win[i]
            win[i] = code
            self.bad += (code != 0) - (old != 0)
            self._i = (i + 1) % W

    def text(self) -> str:
        w = self._win
        return (f"{w.count(_BAD_FRAME)} corrupt (CRC/format), {w.count(_LOST_FRAME)} lost, "
                f"{w.count(_LATE_FRAME)} reordered of the last {len(w)} frames")


class HostSession:
    """The driver's link state machine (module docstring). ``cfg`` holds the driver node's
    parameters by name (:data:`SESSION_PARAMS` and ``freeze_gc``); ``link`` is a transport or None (opened by
    :meth:`open`); ``port`` the node's side (module docstring). Raises ValueError (one
    line) on parameters that contradict each other, and on a missing or unusable key file
    (:class:`~.secure.KeyFileError`).

    The node's rx thread runs :meth:`run` and its tx thread :meth:`offer` / :meth:`forward`
    and :meth:`heartbeat`; ``running`` (a callable) says whether to go on.
    """

    def __init__(self, cfg: dict, port, link=None) -> None:
        if cfg["transport"] == "serial" and not cfg["device"]:
            raise ValueError("seat_driver: parameter device must name the serial device "
                             "(e.g. /dev/ttyUSB0) with transport serial")
        if cfg["force_limit_n"] > cfg["ka"]:
            raise ValueError(f"seat_driver: parameter force_limit_n must be <= ka "
                             f"({cfg['ka']:g} N, the force at u = 1), got "
                             f"{cfg['force_limit_n']!r}")
        self.ring = None
        if not cfg["insecure_link"]:
            if not cfg["key_file"]:
                raise ValueError("seat_driver: parameter key_file is required: protocol "
                                 "version 2 authenticates every frame with the device's key "
                                 "(make one with `seatstack keygen PATH` and install it on "
                                 "the device; insecure_link: true speaks the unauthenticated "
                                 "version 1)")
            self.ring = KeyRing.from_file(cfg["key_file"])
        self.cfg = cfg
        self.port = port
        self.dt_s = 1.0 / cfg["rate_hz"]
        self.dt_ns = int(round(1e9 * self.dt_s))
        self.timeout_steps = max(1, int(round(cfg["command_timeout_s"] / self.dt_s)))
        self.max_steps = int(round(cfg["duration_s"] / self.dt_s)) if cfg["duration_s"] else 0
        self.lockstep = bool(cfg["lockstep"])
        self.link = link
        self.quality = LinkQuality(cfg["link_window_frames"], cfg["link_error_limit"])
        # the device rules' command acceptance (seat_sim.device): the newest accepted ROS
        # command answers sample rules.j; the device itself arbitrates what it applies
        self.rules = CommandRules(self.timeout_steps, window=LAT_RING)
        self._pub_wall = np.zeros(LAT_RING, dtype=np.int64)
        self.latency = LatencyRing(LAT_RING)
        self._tx_seq = 0
        self._tx_lock = threading.Lock()
        self.c = dict(published=0, measurements=0, stale_samples=0, sample_gaps=0,
                      device_restarts=0, unexpected_frames=0, cmd_received=0,
                      cmd_frame=0, cmd_sent=0,
                      cmd_withheld=0, force_limited=0, passive_sent=0, heartbeats=0,
                      stale_events=0, link_fault_events=0, link_lost_events=0,
                      hw_watchdog_events=0, hw_fault_events=0, lost_contact_steps=0,
                      lockstep_flush_timeouts=0, cmd_inactive=0, cmd_conflicts=0)
        # only the pinned controller's commands are offered (the node gives the GIDs)
        self.pin = PublisherPin(parse_gid(cfg["command_publisher_gid"]))
        self.active = False           # lifecycle: HOST_READY and commands only while active
        self.active_since = 0.0       # monotonic time of the activation [s]
        self.alive = True             # the host is up (False: its heartbeat drops HOST_READY)
        self.done = False             # the drive ended (device, duration, a fatal status)
        self.exit_code = 0
        self.flushing = 0.0           # lockstep: time.monotonic() the readers' wait began, or 0
        self.reset()

    # ------------------------------------------------------------------ link
    def link_name(self) -> str:
        cfg = self.cfg
        return (self.link.describe() if self.link is not None else
                f"udp {cfg['host']}:{cfg['port']}" if cfg["transport"] == "udp"
                else f"serial {cfg['device']}")

    def open(self) -> None:
        """Open the link if it is closed (say which protocol it speaks, a WARN for version
        1). Raises :class:`~.transport.TransportError`."""
        if self.link is None:
            self.link = open_host_link(self.cfg)
            if self.ring is None:
                self.port.warn(INSECURE_WARNING)
            else:
                self.port.info(f"protocol version 2 on {self.link.describe()}, "
                               f"{self.ring.describe()}")

    def close(self) -> None:
        """Close the link and forget the device (a new link starts from nothing)."""
        if self.link is not None:
            self.link.close()
            self.link = None
        self.reset()

    def reset(self) -> None:
        """What this host knows of the device and of the drive: nothing (a new link)."""
        self.seq = SequenceTracker()
        self.sec = SecureLink(self.ring, HOST) if self.ring is not None else None
        self._errors_seen = 0
        self.stamp0_ns = 0
        self.k = -1               # newest published sample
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

    # ------------------------------------------------------------------ frames out
    def send(self, payload) -> bool:
        with self._tx_lock:
            s = self._tx_seq
            self._tx_seq = (s + 1) & 0xFFFF
            return self.link.send(pack(payload, s, time.monotonic_ns(), self.sec))

    def send_passive(self, k: int) -> None:
        self.send(Command(max(k, 0), CommandMode.FORCE_N, 0.0, CMD_PASSIVE))
        self.c["passive_sent"] += 1

    def heartbeat(self) -> None:
        """The host's status frame: its counters, and HOST_READY while ready and alive."""
        st = self.link.stats
        sec = self.sec
        self.send(Status(max(self.k, 0), self.dt_ns, int(Flag.HOST_READY) if self.ready
                         and self.alive else 0, 0, 0, st.frames, st.frames_tx,
                         st.crc_errors, st.bad_frames + st.version_errors, self.seq.lost,
                         self.seq.reordered, self.c["cmd_sent"], 0, 0,
                         self.c["force_limited"], 0, self.rules.counters["cmd_foreign"],
                         *((sec.rx_fresh, sec.auth_failed, sec.replayed) if sec else ())))
        self.c["heartbeats"] += 1

    def go_passive(self) -> None:
        """Tell the device to go passive and that this host is no longer ready."""
        self.ready = False
        if self.link is None:
            return
        try:
            self.send_passive(self.k)
            self.heartbeat()
        except Exception:
            pass

    def deactivate(self) -> None:
        """From the next sample on every sample is answered passive."""
        self.active = False
        if self.k >= 0:
            self.send_passive(self.k)

    # ------------------------------------------------------------------ rx
    def run(self, running) -> None:
        """The rx thread's work: the bring-up, then every frame until ``running()`` is False
        or the drive is done."""
        if not self.handshake(running):
            return
        if self.cfg["freeze_gc"]:
            from seat_common.loop import freeze_gc
            freeze_gc()
        while running() and not self.done:
            self.receive(0.005)
            self.check_link(time.monotonic())

    def receive(self, timeout_s: float) -> None:
        """Take the frames that arrive within ``timeout_s`` [s] and act on each."""
        frames = self.link.recv(timeout_s)
        now = time.monotonic()
        errors = self.link.stats.errors
        if errors != self._errors_seen:
            self.quality.push(_BAD_FRAME, errors - self._errors_seen)
            self._errors_seen = errors
        sec = self.sec
        for f in frames:
            if sec is not None and not sec.authentic(f):
                sec.auth_failed += 1         # forged: it touches nothing
                continue
            # an authentic frame seen before (replayed) is counted and touches nothing; one
            # older than the newest but never seen was reordered on the link
            r = sec.fresh(f) if sec is not None else Auth.OK
            if r is Auth.REPLAYED:
                continue
            ev, n = self.seq.update(f.seq)
            if ev is SeqEvent.GAP:
                self.quality.push(_LOST_FRAME, n)
            elif ev is SeqEvent.LATE or ev is SeqEvent.DUPLICATE or r is Auth.LATE:
                self.quality.push(_LATE_FRAME)
                continue             # older than what we have: never processed
            self.quality.push(_OK_FRAME)
            if f.type is FrameType.MEASUREMENT:
                if sec is not None:
                    sec.locked = True    # the device runs this challenge: only it, from now
                self.on_measurement(f.payload, now)
            elif f.type is FrameType.STATUS:
                self.on_status(f.payload)
            else:
                self.c["unexpected_frames"] += 1

    def handshake(self, running) -> bool:
        """Find the device (its status frames answer our heartbeats), wait for the
        activation and the graph, then say HOST_READY; True once the first measurement is
        published. ``wait_for_graph_s`` counts from the activation."""
        settle = None
        cfg = self.cfg
        while running() and not self.done:
            self.receive(0.02)
            if self.k >= 0:
                return True
            now = time.monotonic()
            if not self.active:
                settle = None
                continue
            limit = self.active_since + cfg["wait_for_graph_s"]
            if self.dev is not None and not self.ready and self.port.graph_ready():
                if settle is None:
                    settle = now + 0.2   # let the last discovery handshakes settle
                elif now >= settle:
                    self.ready = True
                    self.heartbeat()
                    self.port.info(f"actuator on {self.link.describe()} ready; "
                                   "graph complete: stepping")
            if now > limit:
                what = (f"actuator controller on {self.link.describe()}" if self.dev is None
                        else f"controller on {TOPICS.command} and "
                             f"{cfg['min_subscribers']} subscriber(s) on {TOPICS.state} "
                             f"and {TOPICS.imu}" if not self.ready
                        else f"first measurement from {self.link.describe()}")
                self.port.error(f"no {what} after {cfg['wait_for_graph_s']} s; exiting")
                self.port.report(ERROR, f"waiting for {what} timed out")
                self.exit_code = 3
                return False
        return False

    def on_status(self, s: Status) -> None:
        first = self.dev is None
        self.dev = s
        if s.period_ns != self.dt_ns and not self.done:
            msg = (f"the actuator controller samples every {s.period_ns} ns, parameter "
                   f"rate_hz = {self.cfg['rate_hz']:g} expects {self.dt_ns} ns; exiting")
            self.port.error(msg)
            self.port.report(ERROR, msg)
            self.exit_code = 2
            self.done = True
            return
        self.port.device_found(bool(s.flags & Flag.EMULATED))
        if first:
            self.port.info(f"actuator controller found on {self.link.describe()}: flags "
                           f"{flag_names(s.flags)}, period {s.period_ns} ns")
        self.device_flags(s.flags, s.faults)
        if s.flags & Flag.DRIVE_COMPLETE and self.ready and not self.done:
            self.port.info("the actuator controller reports the end of the drive")
            self.done = True

    def device_flags(self, flags: int, faults: int) -> None:
        self.dev_flags, self.dev_faults = flags, faults
        wd = bool(flags & Flag.WATCHDOG)
        if wd and not self.hw_watchdog and self.ready:
            self.hw_watchdog = True
            self.c["hw_watchdog_events"] += 1
            self.port.report(ERROR, "hardware watchdog tripped: no fresh command frame, "
                             "actuator passive (u = 0)")
        elif not wd and self.hw_watchdog:
            self.hw_watchdog = False
        hard = faults & ~int(Fault.OVERRUN)
        if hard & ~self._faults_reported:
            self.c["hw_fault_events"] += 1
            self.port.report(ERROR, f"actuator fault: {fault_names(hard)}")
        self._faults_reported = hard

    def on_measurement(self, m, now: float) -> None:
        if not self.ready:
            return                       # the device runs from an earlier host: not yet
        c = self.c
        c["measurements"] += 1
        k = m.sample
        port = self.port
        if self.k < 0:
            self.stamp0_ns = port.now_ns() - k * self.dt_ns
            self.rules.restart(k)
        elif k <= self.k:
            if self.k - k < _RESTART_BACK:
                c["stale_samples"] += 1  # older than the newest published: drop
                return
            c["device_restarts"] += 1    # keep the stamps increasing across a restart
            last = self.stamp0_ns + self.k * self.dt_ns
            self.stamp0_ns = max(port.now_ns(), last + self.dt_ns) - k * self.dt_ns
            self.rules.restart(k)
        elif k > self.k + 1:
            c["sample_gaps"] += k - self.k - 1
        self.k = k
        self._pub_wall[k % LAT_RING] = time.time_ns()
        c["published"] += 1
        port.publish_sample(k, self.stamp0_ns + k * self.dt_ns, m)
        if k - 1 >= self.rules.first:
            self._applied(k - 1, m)
        self.last_meas = now
        self.device_flags(m.flags, m.faults)
        if m.flags & Flag.LOST_CONTACT:
            c["lost_contact_steps"] += 1
        if not self.active:
            self.send_passive(k)         # deactivated: u = 0 at the device's next step
        elif self.rules.age(k) >= self.timeout_steps:
            if not self.stale:
                self.stale = True
                c["stale_events"] += 1
                port.report(ERROR, f"stale command: no fresh {TOPICS.command} for "
                            f"{self.rules.age(k) * self.dt_s * 1e3:.1f} ms (timeout), "
                            "commanding passive (u = 0)")
            self.send_passive(k)
        else:
            if self.stale:
                self.stale = False
            if self.link_fault:
                self.send_passive(k)
        if self.lockstep and c["published"] % LOCKSTEP_FLUSH_EVERY == 0:
            # (the device waits meanwhile, up to its --lockstep-wait-s of 30 s: keep below)
            self.flushing = time.monotonic()
            if port.flush_readers(_LOCKSTEP_FLUSH_S):
                c["lockstep_flush_timeouts"] += 1
            self.flushing = 0.0
            self.last_meas = time.monotonic()    # the wait is this host's, not the link's
        if self.max_steps and k >= self.max_steps:
            port.info(f"drive complete: sample {k}")
            self.done = True

    def _applied(self, j: int, m) -> None:
        """/seat/applied for step j -> j+1 (stamp of sample j): the u the device reports it
        applied over that step (``applied_u``), and why: passive when the device says so
        (its watchdog, or a passive command), else fresh when the newest command this host
        sent answers sample j, else held. The age is j minus that command's sample."""
        ref = self.rules.j
        if not self.active:
            why = APPLIED_INACTIVE
        elif m.flags & (Flag.WATCHDOG | Flag.COMMANDED_PASSIVE) or not m.flags & Flag.ACTIVE:
            why = APPLIED_PASSIVE
        elif ref >= j:
            why = APPLIED_FRESH
        else:
            why = APPLIED_HELD
        if self.rules.stranger_seen() and why in (APPLIED_FRESH, APPLIED_HELD):
            why = APPLIED_FOREIGN        # a stranger's command was refused; u is the host's
        age = max(j - ref, 0) if ref >= self.rules.first else -1
        self.port.publish_applied(self.stamp0_ns + j * self.dt_ns, why, age, m.applied_u)

    def check_link(self, now: float) -> None:
        """A lost link (no measurement for ``link_timeout_s``) and a faulty one (the
        window): say so once, and command passive while it lasts."""
        if self.k >= 0:
            age = now - self.last_meas
            # lockstep: while the answer to the newest sample is outstanding, the device is
            # waiting on this host, so its silence is not a lost link; once it has the
            # answer, it steps on when the machine lets it, which on a loaded machine can take
            # longer than the real-time link timeout: the link counts as lost only after
            # _LOCKSTEP_LINK_S (a passive command sent earlier would reach the device as the
            # answer to its next sample)
            waiting = self.lockstep and self.rules.j < self.k and not self.stale
            limit = max(self.cfg["link_timeout_s"], _LOCKSTEP_LINK_S) if self.lockstep \
                else self.cfg["link_timeout_s"]
            if age > limit and not waiting:
                if not self.link_lost:
                    self.link_lost = True
                    self.c["link_lost_events"] += 1
                    if self.sec is not None:
                        self.sec.locked = False  # a device that restarted has a new challenge
                    self.port.report(
                        ERROR, f"link lost: no measurement from {self.link.describe()} for "
                        f"{age * 1e3:.0f} ms; commanding passive (u = 0)")
                if now >= self._next_passive:
                    self.send_passive(self.k)
                    self._next_passive = now + 0.01
            elif self.link_lost:
                self.link_lost = False
                self.port.info("link restored")
        q = self.quality
        if not self.link_fault and q.bad >= q.fault_on:
            self.link_fault = True
            self.c["link_fault_events"] += 1
            self.port.report(ERROR, f"link fault: {q.text()}; commanding passive (u = 0)")
        elif self.link_fault and q.bad <= q.fault_off:
            self.link_fault = False
            self.port.info("link quality restored")

    # ------------------------------------------------------------------ tx
    def offer(self, stamp_ns: int, frame_id: str, notice: float, u: float,
              received_ns: int):
        """A command from the graph (stamp [ns], frame, ``vector.x``, u [-], receive time
        [ns]): the simulator's rules; ``(sample, u)`` of an acceptable command, else None."""
        c = self.c
        c["cmd_received"] += 1
        if notice == CMD_NOTICE_PASSIVE:
            c["cmd_notices"] = c.get("cmd_notices", 0) + 1   # not an answer (interfaces.py)
            return None
        if frame_id != self.cfg["frame_id"]:
            c["cmd_frame"] += 1      # not a command for this seat's frame
            return None
        j = sample_of_stamp(stamp_ns, self.stamp0_ns, self.dt_ns)
        if not self.rules.offer(j, u, self.k):
            return None                  # foreign, late or NaN: counted by the rules
        self.latency.add(received_ns - self._pub_wall[j % LAT_RING])
        return j, self.rules.u

    def forward(self, j: int, u: float) -> None:
        """Send the accepted command answering sample j as a force setpoint F = k_a u
        (limited to ``force_limit_n``), unless inactive or the link is faulty."""
        if not self.active:
            self.c["cmd_inactive"] += 1     # deactivated: the rx thread commands passive
            return
        if self.link_fault or self.link_lost or self.done:
            self.c["cmd_withheld"] += 1     # the rx thread commands passive meanwhile
            return
        cfg = self.cfg
        f = cfg["ka"] * u
        lim = cfg["force_limit_n"]
        if f > lim or f < -lim:
            self.c["force_limited"] += 1
            f = lim if f > lim else -lim
        if cfg["command_mode"] == "force":
            cmd = Command(j, CommandMode.FORCE_N, f, 0)
        else:
            cmd = Command(j, CommandMode.NORMALIZED, f / cfg["ka"], 0)
        if self.send(cmd):
            self.c["cmd_sent"] += 1

    # ------------------------------------------------------------------ diagnostics
    def values(self, latency: bool = False) -> dict:
        """Counters for /diagnostics (``latency``: add the percentiles; sorts 16k values)."""
        link = self.link
        st = link.stats if link is not None else LinkStats()
        q = self.seq
        v = dict(self.c)
        rc = self.rules.counters
        v.update(cmd_nan=rc["cmd_nan"], cmd_clamped=rc["cmd_clamped"],
                 cmd_foreign=rc["cmd_foreign"], cmd_late=rc["cmd_late"],
                 foreign_publisher=rc["foreign_publisher"])
        v.update(frames_rx=st.frames, frames_tx=st.frames_tx, crc_errors=st.crc_errors,
                 version_errors=st.version_errors, bad_frames=st.bad_frames,
                 garbage_bytes=st.garbage_bytes, send_errors=st.send_errors,
                 recv_errors=st.recv_errors, seq_lost=q.lost, seq_reordered=q.reordered,
                 seq_duplicates=q.duplicates, seq_resyncs=q.resyncs,
                 link_window_bad=self.quality.bad, link=self.link_name(),
                 last_link_error=st.last_error or "none")
        d = self.dev
        if d is not None:
            v.update(hw_flags=flag_names(self.dev_flags), hw_faults=fault_names(
                self.dev_faults), hw_watchdog_trips=d.watchdog_trips, hw_frames_rx=d.frames_rx,
                hw_crc_errors=d.crc_errors, hw_bad_frames=d.bad_frames,
                hw_seq_lost=d.seq_lost, hw_seq_reordered=d.seq_reordered,
                hw_cmd_fresh=d.cmd_fresh, hw_cmd_held=d.cmd_held,
                hw_passive_steps=d.passive_steps, hw_saturated=d.saturated,
                hw_overruns=d.overruns, hw_cmd_rejected=d.cmd_rejected)
        if latency:
            v.update(self.latency.percentiles_ms())
        v["protocol_version"] = VERSION_V1 if self.sec is None else VERSION_V2
        if self.sec is not None:
            v.update(self.sec.counters(), keys=self.ring.describe())
            if d is not None:
                v.update(hw_auth_failed=d.auth_failed, hw_replayed=d.replayed)
        v["sim_time_s"] = max(self.k, 0) * self.dt_s
        return v

    def lockstep_wait(self) -> tuple[str, float]:
        """Lockstep: what the drive waits for (``readers``, ``answer``, ``device`` or "")
        and since when (time.monotonic() [s], or 0)."""
        if self.flushing:
            return "readers", self.flushing
        if self.k >= 0 and not self.done:
            return ("answer" if self.rules.j < self.k else "device"), self.last_meas
        return "", 0.0

    def health(self, lifecycle: str, stalled: str = "", waited_s: float = 0.0) -> tuple:
        """``(level, message)`` of the periodic /diagnostics status (``stalled``: what a
        lockstep drive has waited ``waited_s`` [s] for, or "")."""
        hard = self.dev_faults & ~int(Fault.OVERRUN)
        if self.exit_code:
            return ERROR, f"stopped with exit code {self.exit_code}"
        if self.link is None:
            return WARN, f"lifecycle {lifecycle}: link closed"
        if not self.active and self.k >= 0:
            return WARN, f"lifecycle {lifecycle}: commanding passive (u = 0)"
        if self.link_lost:
            return ERROR, (f"link lost: no measurement from {self.link_name()}; "
                           "commanding passive (u = 0)")
        if self.link_fault:
            return ERROR, f"link fault: {self.quality.text()}; commanding passive (u = 0)"
        if hard:
            return ERROR, f"actuator fault: {fault_names(hard)}"
        if self.hw_watchdog:
            return ERROR, "hardware watchdog tripped: actuator passive (u = 0)"
        if self.stale:
            return ERROR, (f"stale command: no fresh {TOPICS.command}; commanding "
                           "passive (u = 0)")
        if self.pin.strangers:
            return ERROR, self.pin.error(TOPICS.command)
        if stalled:
            return (WARN if waited_s >= 5.0 else OK,
                    f"lockstep: stalled {waited_s:.0f} s, waiting for {stalled}")
        if self.k < 0:
            return WARN, (f"waiting for the actuator controller on {self.link_name()}"
                          if self.dev is None else "waiting for the controller and subscribers")
        st = self.link.stats
        q = self.seq
        rc = self.rules.counters
        if (st.crc_errors or q.lost or q.reordered or rc["cmd_nan"] or rc["cmd_foreign"]
                or self.c["cmd_frame"] or st.bad_frames or rc["foreign_publisher"]):
            return WARN, "running; link errors or bad commands counted"
        sec, d = self.sec, self.dev
        if sec is None:
            return WARN, "running; " + INSECURE_WARNING
        if sec.auth_failed or sec.replayed or (d is not None and (d.auth_failed
                                                                   or d.replayed)):
            return WARN, "running; forged or replayed frames refused and counted"
        return OK, "running"

"""A stand-in for the seat's embedded actuator controller: ``python -m seat_hardware.emulator``.

A separate process with no ROS. It speaks :mod:`.protocol` over UDP, a serial device or a
pty it creates, and steps the plant at 1 kHz of device time, in real time, sleeping to
absolute deadlines: the same exact-ZOH model (:func:`seat_sim.discrete.discretize`) and the
same compiled step (:func:`seat_sim.kernels.plant_step`) as the simulator node. It computes
the road itself (:class:`road_profile.SyntheticRoad` and :func:`road_profile.road_time_series`,
or a measured CSV road, with the ``--road-event`` humps, potholes and steps on top), so the
same ``--road-class/--seed/--speed/--road-event`` give the road of the ``road_profile`` node
and of the offline engine, sample for sample.

Life cycle: it waits for a host heartbeat carrying ``HOST_READY`` (``--wait-host-s``), then
sends measurement k = 0 and steps. Step k -> k+1 applies the command whose ``ref_sample`` is
k (fresh), else holds the newest accepted one (held); at each tick it waits up to
``--command-grace-ms`` (0.5 ms) for that fresh command, like the simulator node. Its **hardware watchdog** runs on
device time, independent of the host and of ROS: once the newest accepted command answers a
sample ``--watchdog-ms`` or more old (counted in device ticks), the emulator applies u = 0,
sets ``WATCHDOG`` in every frame, counts a trip, and resumes with the next command that is
recent enough. The acceptance rules and this timeout are the simulator's own
(:mod:`seat_sim.device`), so the two plants behave the same.
A command is converted with the actuator model of the plant: force setpoints F [N] become
u = F / k_a, u is limited to ``--force-limit-n`` / k_a (<= 1), and F_a follows with the
first-order lag T_a (eq. 4).

On an overrun the missed steps are integrated with the held command (the physics stays
exact); their measurements go out late, each with its own sample counter, so the record
stays complete (as the simulator publishes an overrun's samples). With ``--duration-s`` it
stops at the end of the drive, repeats ``DRIVE_COMPLETE`` in its status until the host
drops ``HOST_READY`` (at most 2 s), and exits 0.

``--lockstep`` (software in the loop): device time no longer follows the wall clock. Step
k -> k+1 waits until the command answering sample k has arrived (at most
``--lockstep-wait-s``, 30 s), so every step applies a fresh command whatever the load, and a host
in lockstep too (``seatstack run --plant driver --lockstep``) computes exactly what the
offline engine computes. The watchdog then counts device time: a host silent for longer
than the wait is stepped past at full speed, u = 0 after ``--watchdog-ms`` of device time.

Fault injection (``--fault KIND:PROB[:START_S[:END_S]]``, repeatable) damages frames the
emulator sends, between two sample times: drop, corrupt, reorder, garbage, tamper (a copy
with one payload bit flipped and the CRC recomputed, sent before the frame).

The link speaks protocol version 2 (:mod:`.secure`) with the key(s) of ``--key-file``: a
frame whose MAC fails is counted ``auth_failed``, one that is authentic but not fresh (of
another challenge, seen before, or older than the 64-value window) ``replayed``; neither is
applied, neither moves the address it sends to, and the watchdog counts from the newest
*accepted* command. An authentic frame older than the newest but never seen was reordered
on the link: counted as such, not applied. An authentic frame it refuses is answered with one status frame (at most 10 per
second) to its sender, so that a host that restarted learns the challenge and where its
counter stands. ``--insecure-link`` speaks version 1 instead (no authentication; a warning
at start). ``--record PATH`` writes the device's own record of each step (k, u applied,
reason code) as a ``.npy`` array at exit.

Exit codes: 0 end of drive or SIGINT/SIGTERM; 2 bad arguments; 3 no host within
``--wait-host-s``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from road_profile.csv_road import MeasuredRoad
from road_profile.events import parse_event
from road_profile.synthesis import RoadSpec, SyntheticRoad
from road_profile.timebase import road_time_series
from seat_common.deadline import wait_for_deadline
from seat_common.loop import freeze_gc
from seat_sim.device import SeatDevice
from seat_sim.kernels import warm_up
from seat_sim.params import PARAM_UNITS, TABLE1

from .protocol import (CMD_PASSIVE, VERSION_V1, VERSION_V2, CommandMode, Fault, Flag,
                       FrameType, Measurement, SequenceTracker, SeqEvent, Status,
                       pack_measurement, pack_status)
from .secure import DEVICE, Auth, KeyRing, SecureLink
from .transport import (DEFAULT_PORT, FaultInjector, SerialTransport, TransportError,
                        UdpTransport, open_pty, parse_fault)

__all__ = ["EmulatorConfig", "Emulator", "parse_args", "main"]

_ROAD_CHUNK = 100        # road samples computed at a time
_STATUS_PERIOD_S = 0.1   # status frames at 10 Hz (and at once on a change)
_ANSWER_PERIOD_S = 0.1   # at most one answer per this time to frames it refused [s]
INSECURE_WARNING = ("insecure link: protocol version 1, frames are not authenticated; "
                    "anyone who can send to this link can command the actuator")


class _KeySeal:
    """Seal with one key id of a SecureLink (the answer to a host using another key)."""

    def __init__(self, sec: SecureLink, kid: int) -> None:
        self.sec, self.kid = sec, kid

    def seal(self, data: bytes) -> bytes:
        return self.sec.seal(data, self.kid)


@dataclass
class EmulatorConfig:
    """Everything that defines one emulator run (SI units unless named otherwise)."""

    transport: str = "udp"            # udp | serial | pty
    host: str = "127.0.0.1"           # udp: address to bind
    port: int = DEFAULT_PORT          # udp: port to bind
    device: str = ""                  # serial: tty path
    baud: int = 0                     # serial: line speed (0 = unchanged)
    pty_link: str = ""                # pty: symlink to create to the slave
    rate_hz: float = 1000.0           # device tick rate [Hz]
    watchdog_ms: float = 10.0         # hardware watchdog [ms]
    command_grace_ms: float = 0.5     # wait this long at a tick for the fresh command [ms]
    road_class: str = "B"
    seed: int = 0
    speed_kmh: float = 100.0
    road_csv: str = ""
    road_events: tuple = ()           # road_profile.events objects or specs, on top of the road
    n_harmonics: int = 1000
    n_min_cycles_m: float = 0.011
    n_max_cycles_m: float = 2.83
    duration_s: float = 0.0           # 0 = until stopped
    wait_host_s: float = 60.0         # 0 = forever
    plant: dict = field(default_factory=dict)   # Table 1 overrides, e.g. {"m1": 90.0}
    force_limit_n: float = 0.0        # 0 = k_a (u limited to [-1, 1])
    stroke_limit_m: float = 0.0       # OVERTRAVEL fault beyond this stroke (0 = off)
    accel_noise_std: float = 0.0      # accelerometer white noise [m/s^2]
    accel_bias: float = 0.0           # seat accelerometer bias [m/s^2]
    noise_seed: int = 0
    state_block: bool = True          # send the plant state (False: emulate a real seat)
    faults: tuple = ()                # FaultSpec tuples
    fault_seed: int = 0
    rt_priority: int = 0
    summary: str = ""                 # write the final counters to this JSON file
    lockstep: bool = False            # device time advances when the answer arrives
    lockstep_wait_s: float = 30.0     # lockstep: wait this long for an answer [s]
    key_file: str = ""                # protocol version 2: the device's key(s)
    insecure_link: bool = False       # protocol version 1: no authentication
    record: str = ""                  # write the device's record of each step here (.npy)


def _log(msg: str) -> None:
    print(f"emulator: {msg}", flush=True)


class Emulator:
    """The device: transport, plant, road, watchdog and counters. :meth:`run` drives it.

    Raises
    ------
    ValueError
        A bad parameter, road or link (one line; :func:`main` prints it as ``ERROR:``).
    """

    def __init__(self, cfg: EmulatorConfig) -> None:
        self.cfg = cfg
        if not (math.isfinite(cfg.rate_hz) and 10.0 <= cfg.rate_hz <= 10000.0):
            raise ValueError(f"--rate-hz must be in [10, 10000] Hz, got {cfg.rate_hz!r}")
        if not (math.isfinite(cfg.watchdog_ms) and cfg.watchdog_ms > 0):
            raise ValueError(f"--watchdog-ms must be > 0 ms, got {cfg.watchdog_ms!r}")
        if not (math.isfinite(cfg.speed_kmh) and cfg.speed_kmh > 0):
            raise ValueError(f"--speed must be > 0 km/h, got {cfg.speed_kmh!r}")
        if not (math.isfinite(cfg.command_grace_ms)
                and 0.0 <= cfg.command_grace_ms < 900.0 / cfg.rate_hz):
            raise ValueError(f"--command-grace-ms must be in [0, {900.0 / cfg.rate_hz:g}) ms "
                             f"(under 90 % of a tick), got {cfg.command_grace_ms!r}")
        self.params = TABLE1.with_(**cfg.plant)
        self.dt_s = 1.0 / cfg.rate_hz
        self.dt_ns = int(round(1e9 * self.dt_s))
        self.wd_steps = max(1, int(round(cfg.watchdog_ms * 1e-3 / self.dt_s)))
        ka = self.params.ka
        flim = cfg.force_limit_n if cfg.force_limit_n > 0 else ka
        self.u_limit = min(1.0, flim / ka)
        # the device rules (seat_sim.device): the watchdog is the rules' fail-passive timeout,
        # counted in device ticks from the sample the newest accepted command answers
        self.device = SeatDevice(self.params, self.dt_s, self.wd_steps, u_limit=self.u_limit,
                                 accel_noise_std=cfg.accel_noise_std,
                                 accel_bias=cfg.accel_bias, noise_seed=cfg.noise_seed)
        self.rules = self.device.rules
        self.model = self.device.model
        if not (math.isfinite(cfg.lockstep_wait_s) and cfg.lockstep_wait_s > 0):
            raise ValueError(f"--lockstep-wait-s must be > 0 s, got {cfg.lockstep_wait_s!r}")
        self.max_steps = int(round(cfg.duration_s / self.dt_s)) if cfg.duration_s > 0 else 0
        if cfg.road_csv:
            self.road = MeasuredRoad.from_csv(cfg.road_csv, events=cfg.road_events)
        else:
            self.road = SyntheticRoad(RoadSpec(cfg.road_class, cfg.seed, cfg.n_min_cycles_m,
                                               cfg.n_max_cycles_m, cfg.n_harmonics,
                                               events=cfg.road_events))
        if math.isfinite(self.road.length_m):
            last = int(self.road.length_m / (cfg.speed_kmh / 3.6) / self.dt_s)
            self.max_steps = min(self.max_steps, last) if self.max_steps else last
        self._road = np.zeros(0)
        self._road_k0 = 0
        self._pty = None
        if cfg.insecure_link:
            self.sec = None
        elif not cfg.key_file:
            raise ValueError("--key-file is required: protocol version 2 authenticates every "
                             "frame (make a key with `seatstack keygen PATH`; --insecure-link "
                             "speaks the unauthenticated version 1)")
        else:
            self.sec = SecureLink(KeyRing.from_file(cfg.key_file), DEVICE)
        self.versions = (VERSION_V1,) if self.sec is None else (VERSION_V2,)
        self._next_answer = 0.0
        self._record: list = []
        self.link = self._open_link()
        self.tx = FaultInjector(self.link, cfg.faults, cfg.fault_seed) if cfg.faults \
            else self.link
        self.host_seq = SequenceTracker()
        self._seq = 0
        self.k = 0
        self.running = True
        self.started = False
        self.complete = False
        self.tripped = False
        self._tripped_at = (0, -1)
        self._flags_changed = False
        self._faults_latched = 0
        self.host_flags = 0
        # the device's counters (steps, missed, passive, refused, lost contact) and the link's
        self.c = self.device.counters
        self.c.update(cmd_rx=0, cmd_rejected=0, cmd_bad_mode=0, overruns=0, overrun_steps=0,
                      measurements_tx=0, status_tx=0, lockstep_timeouts=0)
        self._silent_since = None        # lockstep: newest answer when a wait timed out

    # ------------------------------------------------------------------ link
    def _open_link(self):
        cfg = self.cfg
        v = self.versions
        if cfg.transport == "udp":
            link = UdpTransport((cfg.host, cfg.port), learn_peer=self.sec is None, versions=v)
        elif cfg.transport == "serial":
            if not cfg.device:
                raise ValueError("--device is required with --transport serial")
            link = SerialTransport(cfg.device, baud=cfg.baud, versions=v)
        elif cfg.transport == "pty":
            self._pty = open_pty(cfg.pty_link or None)
            link = SerialTransport(fd=self._pty.master, configure=False, versions=v)
            link.device = self._pty.path
        else:
            raise ValueError(f"--transport must be udp, serial or pty, got {cfg.transport!r}")
        return link

    def _next_seq(self) -> int:
        s = self._seq
        self._seq = (s + 1) & 0xFFFF
        return s

    # ------------------------------------------------------------------ road
    def zeta(self, k: int) -> float:
        """Road elevation under the tyre at sample k [m] (computed in chunks)."""
        i = k - self._road_k0
        if 0 <= i < self._road.shape[0]:
            return float(self._road[i])
        n = _ROAD_CHUNK
        if math.isfinite(self.road.length_m):       # a measured road ends: stay on it
            n = max(1, min(n, self.max_steps + 1 - k))
        self._road = road_time_series(self.road, self.cfg.speed_kmh, self.dt_s, n,
                                      start_index=k)
        self._road_k0 = k
        return float(self._road[0])

    # ------------------------------------------------------------------ frames in
    def _drain(self, timeout_s: float = 0.0) -> None:
        sec = self.sec
        for f, addr in self.link.recv_from(timeout_s):
            if sec is not None:
                r = sec.check(f)
                if r is Auth.AUTH_FAILED or r is Auth.REPLAYED:
                    if r is Auth.REPLAYED:
                        self._answer(addr, f.sec.key_id)
                    continue                 # never applied, never moves the peer
                if r is Auth.OK:
                    self.link.set_peer(addr)     # only the newest authentic frame does
            else:
                r = None
            ev, _n = self.host_seq.update(f.seq)
            if ev in (SeqEvent.LATE, SeqEvent.DUPLICATE) or r is Auth.LATE:
                continue                     # reordered: older than what it has
            if f.type is FrameType.COMMAND:
                self._on_command(f.payload)
            elif f.type is FrameType.STATUS:
                self.host_flags = f.payload.flags

    def _on_command(self, cmd) -> None:
        """A command frame: the protocol's part (mode, force to u = F / k_a), then the
        device rules decide (seat_sim.device.CommandRules.offer)."""
        c = self.c
        c["cmd_rx"] += 1
        if not self.started:
            return
        if cmd.mode not in (CommandMode.NORMALIZED, CommandMode.FORCE_N):
            c["cmd_bad_mode"] += 1
            c["cmd_rejected"] += 1
            return
        u = cmd.value / self.params.ka if cmd.mode == CommandMode.FORCE_N else cmd.value
        if not self.rules.offer(cmd.ref_sample, u, self.k, bool(cmd.flags & CMD_PASSIVE)):
            c["cmd_rejected"] += 1

    # ------------------------------------------------------------------ frames out
    def flags(self) -> int:
        r = self.rules
        j, passive = r.j, r.commanded_passive
        f = 0
        if self.started:
            f |= Flag.RUNNING
        if self.cfg.state_block:
            f |= Flag.EMULATED
        if self.tripped:
            f |= Flag.WATCHDOG
        elif passive:
            f |= Flag.COMMANDED_PASSIVE
        elif j >= 0 and self.started:
            f |= Flag.ACTIVE
        if r.saturated:
            f |= Flag.SATURATED
        if self.complete:
            f |= Flag.DRIVE_COMPLETE
        return int(f)

    def _status(self) -> Status:
        st = self.link.stats
        hs = self.host_seq
        c = self.c
        sec = self.sec
        return Status(self.k, self.dt_ns, self.flags(), self._faults_latched,
                      c["fail_passive_events"], st.frames, st.frames_tx, st.crc_errors,
                      st.bad_frames + st.version_errors, hs.lost, hs.reordered,
                      c["steps"] - c["missed_steps"], c["missed_steps"], c["passive_steps"],
                      c["cmd_clamped"], c["overruns"], c["cmd_rejected"],
                      *((sec.rx_fresh, sec.auth_failed, sec.replayed) if sec else ()))

    def _send_status(self) -> None:
        s = self._status()
        self._faults_latched &= ~int(Fault.OVERRUN)
        self.tx.now_s = self.k * self.dt_s
        self.tx.send(pack_status(s, self._next_seq(), time.monotonic_ns(), self.sec))
        self.c["status_tx"] += 1

    def _answer(self, addr, kid: int) -> None:
        """One status frame to the sender of an authentic frame that was refused (a host
        that restarted learns the challenge and ``ack_freshness``), at most 10 per second."""
        now = time.monotonic()
        if now < self._next_answer:
            return
        self._next_answer = now + _ANSWER_PERIOD_S
        data = pack_status(self._status(), self._next_seq(), time.monotonic_ns(),
                           _KeySeal(self.sec, kid))
        self.link.send_to(data, addr)

    def _send_measurement(self, k: int, u_applied: float) -> None:
        cfg = self.cfg
        d = self.device
        x = d.x
        lost = d.counters["lost_contact_steps"]
        seat, floor, stroke, tyre = d.sample(self.zeta(k))
        flags = self.flags()
        if d.counters["lost_contact_steps"] != lost:
            flags |= Flag.LOST_CONTACT
        faults = self._faults_latched
        if cfg.stroke_limit_m > 0 and abs(stroke) > cfg.stroke_limit_m:
            faults |= Fault.OVERTRAVEL
        m = Measurement(
            k, flags, int(faults), seat, floor, stroke, d.actuator_force_n, u_applied,
            (x[0], x[1], x[2], x[3], x[4], x[5], x[6]) if cfg.state_block else None,
            tyre if cfg.state_block else None)
        self.tx.now_s = k * self.dt_s
        self.tx.send(pack_measurement(m, self._next_seq(), time.monotonic_ns(), self.sec))
        self.c["measurements_tx"] += 1

    # ------------------------------------------------------------------ the step
    def _step(self, k: int) -> float:
        """Step k -> k+1 with the command the device rules select (fresh, held, or 0 by
        the watchdog); returns the u applied [-]."""
        u, why, _age = self.device.step(k, self.zeta(k))
        if self.cfg.record:
            self._record.append((k, u, why))
        r = self.rules
        if r.timed_out and not self.tripped:
            self._tripped_at = (k, r.j)
        if r.timed_out != self.tripped:
            self._flags_changed = True
        self.tripped = r.timed_out
        return u

    # ------------------------------------------------------------------ run
    def _wait_for_host(self) -> bool:
        cfg = self.cfg
        limit = time.monotonic() + cfg.wait_host_s if cfg.wait_host_s > 0 else math.inf
        next_status = 0.0
        while self.running:
            self._drain(0.01)
            if self.host_flags & Flag.HOST_READY:
                return True
            now = time.monotonic()
            if now >= next_status:
                self._send_status()
                next_status = now + _STATUS_PERIOD_S
            if now > limit:
                print(f"ERROR: emulator: no host on {self.link.describe()} within "
                      f"{cfg.wait_host_s:g} s", file=sys.stderr, flush=True)
                return False
        return False

    def run(self) -> int:
        """Wait for the host, step the plant in real time, return the exit code."""
        cfg = self.cfg
        warm_up()
        self.zeta(0)
        if self.sec is None:
            _log("WARNING: " + INSECURE_WARNING)
        else:
            _log(f"protocol version 2, {self.sec.ring.describe()}")
        _log(f"listening on {self.link.describe()}; road "
             f"{self.road.describe()} at {cfg.speed_kmh:g} km/h; dt {self.dt_s * 1e3:g} ms; "
             f"watchdog {self.wd_steps} ticks; force limit {self.u_limit * self.params.ka:g} N")
        if self._pty is not None:
            print(f"pty: {self._pty.path}", flush=True)
        if not self._wait_for_host():
            self._close()
            return 3 if self.running else 0
        self._apply_rt()
        self.started = True
        _log(f"host ready on {self.link.describe()}; stepping")
        freeze_gc()
        try:
            self._loop()
        finally:
            import gc
            gc.enable()
        self._close()
        return 0

    def _apply_rt(self) -> None:
        if self.cfg.rt_priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.cfg.rt_priority))
            except (OSError, PermissionError) as exc:
                _log(f"rt_priority {self.cfg.rt_priority} not applied: {exc}")

    def _loop(self) -> None:
        self.device.start(self.zeta(0))
        dt_ns = self.dt_ns
        c = self.c
        self._flags_changed = False
        grace_ns = int(round(self.cfg.command_grace_ms * 1e6))
        t0 = time.monotonic_ns()
        k = 0
        u = 0.0
        self._send_measurement(0, 0.0)
        self._send_status()
        next_status = t0 + int(_STATUS_PERIOD_S * 1e9)
        lockstep = self.cfg.lockstep
        while self.running:
            if lockstep:
                now, n_steps = self._await_answer(k), 1
            else:
                now, n_steps = wait_for_deadline(t0 + (k + 1) * dt_ns, dt_ns)
            if n_steps > 1:              # overrun: integrate the missed ticks, skip ahead
                c["overruns"] += 1
                c["overrun_steps"] += n_steps - 1
                self._faults_latched |= int(Fault.OVERRUN)
            if not lockstep:
                self._drain()
            if not lockstep and self.rules.j != k and grace_ns > 0:
                # the answer to sample k is usually a fraction of a millisecond away (the
                # simulator node waits the same way: one timing contract for both plants)
                end = now + grace_ns
                while self.rules.j != k and self.running:
                    left = end - time.monotonic_ns()
                    if left <= 0:
                        break
                    self._drain(left * 1e-9)
            for i in range(n_steps):
                u = self._step(k)
                k += 1
                if self.max_steps and k >= self.max_steps:
                    self.complete = True
                if i < n_steps - 1 and not self.complete:
                    # an overrun's samples go out late, with their own counter: the
                    # record stays complete (as the simulator publishes them)
                    self.k = k
                    self._send_measurement(k, u)
                if self.complete:
                    break
            self.k = k
            if self._flags_changed:
                self._flags_changed = False
                if self.tripped:
                    tk, tj = self._tripped_at
                    _log(f"watchdog tripped at sample {tk} (newest command answers sample "
                         f"{tj}): u = 0")
                else:
                    _log(f"watchdog cleared at sample {k}")
                next_status = 0
            self._send_measurement(k, u)
            if now >= next_status:
                self._send_status()
                next_status = now + int(_STATUS_PERIOD_S * 1e9)
            if self.complete:
                _log(f"drive complete: {k} steps")
                self._linger()
                break

    def _await_answer(self, k: int) -> int:
        """Lockstep: wait up to ``lockstep_wait_s`` for the command answering sample k and
        return the wall time [ns]. After a wait that timed out (a dead host) the device steps
        on without waiting, the watchdog counting device time, until a new command arrives."""
        self._drain()
        if self._silent_since is not None:
            if self.rules.j == self._silent_since:
                return time.monotonic_ns()
            self._silent_since = None
        if self.rules.j != k:
            end = time.monotonic_ns() + int(self.cfg.lockstep_wait_s * 1e9)
            while self.rules.j != k and self.running:
                left = end - time.monotonic_ns()
                if left <= 0:
                    self._silent_since = self.rules.j
                    self.c["lockstep_timeouts"] += 1
                    break
                self._drain(min(left * 1e-9, 0.1))
        return time.monotonic_ns()

    def _linger(self, limit_s: float = 2.0) -> None:
        """Repeat DRIVE_COMPLETE until the host drops HOST_READY (its acknowledgement) or
        ``limit_s`` passes: closing the link at once could discard frames still unread."""
        end = time.monotonic() + limit_s
        while self.running and time.monotonic() < end:
            self._send_status()
            self._drain(0.05)
            if not self.host_flags & Flag.HOST_READY:
                return

    def summary(self) -> dict:
        st = self.link.stats
        c = self.c
        out = dict(c, sample=self.k, sim_time_s=self.k * self.dt_s,
                   watchdog_trips=c["fail_passive_events"],
                   cmd_fresh=c["steps"] - c["missed_steps"], cmd_held=c["missed_steps"],
                   saturated=c["cmd_clamped"],
                   frames_rx=st.frames, frames_tx=st.frames_tx, send_errors=st.send_errors,
                   crc_errors=st.crc_errors,
                   bad_frames=st.bad_frames, version_errors=st.version_errors,
                   host_seq_lost=self.host_seq.lost, host_seq_reordered=self.host_seq.reordered,
                   link=self.link.describe())
        if isinstance(self.tx, FaultInjector):
            out["injected"] = dict(self.tx.injected)
        out["protocol_version"] = self.versions[0]
        if self.sec is not None:
            out.update(self.sec.counters())
        return out

    def _close(self) -> None:
        s = self.summary()
        _log("summary " + json.dumps(s, sort_keys=True))
        if self.cfg.summary:
            with open(self.cfg.summary, "w") as fh:
                json.dump(s, fh, indent=1, sort_keys=True)
        if self.cfg.record:
            np.save(self.cfg.record, np.array(self._record, dtype=float).reshape(-1, 3))
        self.link.close()
        if self._pty is not None:
            os.close(self._pty.slave)
            if self.cfg.pty_link and os.path.islink(self.cfg.pty_link):
                os.unlink(self.cfg.pty_link)


# ---------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    def error(self, message: str):   # one line, exit 2 (as the stack's CLI)
        print(f"ERROR: emulator: {message}", file=sys.stderr, flush=True)
        raise SystemExit(2)


def _plant_item(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or name not in PARAM_UNITS:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected NAME=VALUE with NAME one of {', '.join(PARAM_UNITS)}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE must be a number "
                                         f"[{PARAM_UNITS[name]}]") from None


def _road_event_item(text: str):
    try:
        return parse_event(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _fault_item(text: str):
    try:
        return parse_fault(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_args(argv: list[str] | None = None) -> EmulatorConfig:
    """Command line -> :class:`EmulatorConfig` (``--help`` lists every option)."""
    d = EmulatorConfig()
    p = _Parser(prog="python -m seat_hardware.emulator",
                description="Seat actuator controller emulator (protocol v2, no ROS).")
    a = p.add_argument
    a("--transport", choices=("udp", "serial", "pty"), default=d.transport)
    a("--host", default=d.host, help="udp: address to bind [127.0.0.1]")
    a("--port", type=int, default=d.port, help=f"udp: port to bind [{d.port}]")
    a("--device", default=d.device, help="serial: tty device path")
    a("--baud", type=int, default=d.baud, help="serial: line speed, 0 = unchanged [0]")
    a("--pty-link", default=d.pty_link, help="pty: create this symlink to the pty")
    a("--rate-hz", type=float, default=d.rate_hz, help="tick rate in Hz [1000]")
    a("--watchdog-ms", type=float, default=d.watchdog_ms, help="hardware watchdog in ms [10]")
    a("--command-grace-ms", type=float, default=d.command_grace_ms,
      help="at a tick, wait up to this long for the command answering the last sample "
           "before holding the previous one, in ms [0.5]")
    a("--road-class", default=d.road_class, help="A-D (paper) or ISO-A..ISO-H [B]")
    a("--seed", type=int, default=d.seed, help="road seed [0]")
    a("--speed", dest="speed_kmh", type=float, default=d.speed_kmh, help="km/h [100]")
    a("--road-csv", default=d.road_csv, help="measured road CSV instead of a synthetic one")
    a("--road-event", dest="road_events", type=_road_event_item, action="append", default=[],
      metavar="SPEC", help="a discrete event on top of the road, e.g. "
      "hump:circular:h=0.075,l=3.7@100 or step:h=0.03@300 (m; docs/road.md; repeatable)")
    a("--n-harmonics", type=int, default=d.n_harmonics)
    a("--n-min-cycles-m", type=float, default=d.n_min_cycles_m)
    a("--n-max-cycles-m", type=float, default=d.n_max_cycles_m)
    a("--duration-s", type=float, default=d.duration_s, help="drive time, 0 = unbounded [0]")
    a("--wait-host-s", type=float, default=d.wait_host_s,
      help="give up when no host is ready within this time, 0 = wait forever [60]")
    a("--plant", type=_plant_item, action="append", default=[], metavar="NAME=VALUE",
      help="Table 1 override, e.g. --plant m1=90 (repeatable)")
    a("--force-limit-n", type=float, default=d.force_limit_n,
      help="actuator force limit in N, 0 = k_a [0]")
    a("--stroke-limit-m", type=float, default=d.stroke_limit_m,
      help="OVERTRAVEL fault beyond this stroke in m, 0 = off [0]")
    a("--accel-noise-std", type=float, default=d.accel_noise_std, help="m/s^2 [0]")
    a("--accel-bias", type=float, default=d.accel_bias, help="seat accelerometer m/s^2 [0]")
    a("--noise-seed", type=int, default=d.noise_seed)
    a("--no-state", dest="state_block", action="store_false",
      help="send only what a real seat measures (no plant-state block)")
    a("--fault", dest="faults", type=_fault_item, action="append", default=[],
      metavar="KIND:PROB[:START_S[:END_S]]",
      help="damage sent frames: drop, corrupt, reorder, garbage or tamper (repeatable)")
    a("--fault-seed", type=int, default=d.fault_seed)
    a("--rt-priority", type=int, default=d.rt_priority, help="SCHED_FIFO priority, 0 = off")
    a("--summary", default=d.summary, help="write the final counters to this JSON file")
    a("--lockstep", action="store_true",
      help="software in the loop: step k -> k+1 only once the command answering sample k "
           "arrived (device time no longer follows the wall clock; for tests and "
           "`seatstack run --plant driver --lockstep`)")
    a("--lockstep-wait-s", type=float, default=d.lockstep_wait_s,
      help="lockstep: step on without the answer after this long, in s (longer than the "
           "host's own flow-control waits: the driver lets its readers catch up every 250 "
           "samples, up to 20 s) [30]")
    a("--key-file", default=d.key_file,
      help="the device's key file (one key, or two during a rotation; mode 0600; "
           "`seatstack keygen PATH` makes one): protocol version 2")
    a("--insecure-link", action="store_true",
      help="speak protocol version 1: no authentication, anyone who reaches the link can "
           "command the actuator (warned at start)")
    a("--record", default=d.record,
      help="write the device's record of each step (k, u applied, reason) to this .npy")
    ns = p.parse_args(argv)
    values = vars(ns)
    values["plant"] = dict(values["plant"])
    values["faults"] = tuple(values["faults"])
    values["road_events"] = tuple(values["road_events"])
    return EmulatorConfig(**values)


def main(argv: list[str] | None = None) -> int:
    cfg = parse_args(argv)
    try:
        emu = Emulator(cfg)
    except (ValueError, TransportError, OSError) as exc:
        print(f"ERROR: emulator: {exc}", file=sys.stderr, flush=True)
        return 2

    def _stop(*_):
        emu.running = False

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    return emu.run()


if __name__ == "__main__":
    sys.exit(main())

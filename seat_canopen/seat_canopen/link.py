"""The host's side of a CiA 402 drive over CANopen (no ROS): bring-up, the cycle, faults.

Everything protocol-level is python-canopen's: NMT (:class:`canopen.nmt.NmtMaster`), SDO,
the PDO maps, SYNC (:class:`canopen.sync.SyncProducer`), EMCY and the CiA 402 power state
machine (:class:`canopen.profiles.p402.BaseNode402`, each transition checked against the
statusword). This module orders them:

* :meth:`CanopenLink.configure` -- NMT pre-operational; the identity (0x1018) against the
  expected values; cyclic synchronous torque in 0x6502; a fault reset if the drive is in
  FAULT (only here: an explicit configure); SDO writes of the mode (0x6060 = 10), the
  abort connection option (0x6007), the torque limit (0x6072), the heartbeat times (0x1016
  consumer of this host, 0x1017 producer) and the PDO mapping (RPDO 1: controlword,
  target torque, the sample answered (0x2112); TPDOs 1-3, and 4-11 with the emulator's
  plant state);
* :meth:`activate` -- NMT operational, the SYNC cycle, Shutdown and Switch on;
  :meth:`enable` -- Enable operation (the plant starts at the next SYNC);
* :meth:`deactivate` -- zero torque, then Disable operation; :meth:`cleanup` -- NMT stop.

The cycle (:meth:`_cycle`): the host produces SYNC every ``1 / rate_hz`` (absolute
deadlines), or, in lockstep, once the answer to the newest sample was sent (CANopen's own
clock: the drive steps only on SYNC). A command is sent in RPDO 1 the moment it arrives
(:meth:`command`), so it is actuated at the next SYNC. The TPDOs of one SYNC make one
:class:`Sample`. Faults -- an EMCY, a second SYNC producer, a PDO of the wrong length, the
drive's heartbeat lost, the bus gone -- are counted, reported through ``on_event`` and make
the host command zero torque (:attr:`passive`).
"""
from __future__ import annotations

import math
import struct
import threading
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple

import can
import canopen
from canopen.profiles.p402 import BaseNode402

from seat_common.deadline import wait_for_deadline

from .bus import BusErrorWatch, CountingBus, bus_kwargs, parse_bus_options

__all__ = ["LinkConfig", "Sample", "CanopenLink", "LinkError", "Node402", "TPDO_LAYOUT"]

CST = 10
CST_SUPPORTED = 1 << 9          # 0x6502 bit 9: cyclic synchronous torque
SW_HELD, SW_DEADLINE = 0x0100, 0x4000
#: the PDO mapping the host writes: RPDO 1 and TPDOs 1-7 (index, subindex, bits)
RPDO_LAYOUT = ((0x6040, 0, 16), (0x6071, 0, 16), (0x2112, 0, 16))
TPDO_LAYOUT = (((0x6041, 0, 16), (0x6077, 0, 16), (0x6074, 0, 16), (0x2110, 0, 16)),
               ((0x6064, 0, 32), (0x606C, 0, 32)),
               ((0x2120, 0, 32), (0x2121, 0, 32))) + tuple(
                   ((0x2130, i, 64),) for i in range(1, 9))
#: lockstep bring-up: longest wait for the TPDOs of a SYNC before the next [s]
_BRINGUP_SET_WAIT_S = 0.5
_FMT = ("<HhhH", "<ii", "<ff") + ("<d",) * 8
N_TPDO = len(TPDO_LAYOUT)       # 11 with the emulator's state block, 3 without


class LinkError(RuntimeError):
    """A bring-up step failed (one line naming the drive and the step)."""


class Node402(BaseNode402):
    """canopen's CiA 402 node, with transition timeouts for a loaded host [s]."""

    TIMEOUT_SWITCH_STATE_FINAL = 5.0
    TIMEOUT_SWITCH_STATE_SINGLE = 2.0
    TIMEOUT_CHECK_TPDO = 0.5
    TIMEOUT_RESET_FAULT = 2.0


@dataclass
class LinkConfig:
    """The bus, the drive and the cycle (SI units unless named otherwise)."""

    interface: str = "socketcand"
    channel: str = "can0"
    bitrate: int = 1000000
    bus_options: str = ""
    eds: str = ""
    node_id: int = 3
    host_node_id: int = 127           # the host's heartbeat COB-ID is 0x700 + this
    vendor_id: int = 0                # expected 0x1018:1 (0: not checked)
    product_code: int = 0             # expected 0x1018:2 (0: not checked)
    revision: int = 0                 # expected 0x1018:3 (0: not checked)
    rate_hz: float = 1000.0
    heartbeat_ms: int = 20            # the host's heartbeat period [ms]
    consumer_ms: int = 100            # the drive's consumer time for it (0x1016) [ms]
    drive_heartbeat_ms: int = 20      # the drive's heartbeat period (0x1017) [ms]
    drive_timeout_ms: int = 100       # the drive's heartbeat lost after this [ms]
    abort_option: int = 3             # 0x6007: 1 fault, 2 disable voltage, 3 quick stop
    max_torque_pm: int = 32500        # 0x6072 [per mille of the rated torque]
    state_block: bool = True          # map TPDOs 4-11 (the emulator's plant state)
    sdo_timeout_s: float = 1.0
    lockstep: bool = False
    lockstep_wait_s: float = 30.0


class Sample(NamedTuple):
    """The TPDOs of one SYNC: sample ``k`` of the drive [SI]."""

    k: int
    statusword: int
    force_n: float              # torque actual 0x6077 as force [N]
    applied_u: float            # torque demand 0x6074 over the last step, as u [-]
    stroke_m: float             # position actual 0x6064 [m]
    stroke_rate_m_s: float      # velocity actual 0x606C [m/s]
    seat_accel_m_s2: float
    floor_accel_m_s2: float
    state: tuple | None         # the plant state (7,) or None (no state block)
    tyre_n: float               # dynamic tyre force [N] (nan without the state block)


class CanopenLink:
    """The drive on its bus. ``on_sample(Sample)`` is called from the bus thread for each
    complete sample; ``on_event(level, text)`` for every fault (level "ERROR"/"WARN")."""

    def __init__(self, cfg: LinkConfig, on_sample: Callable[[Sample], None],
                 on_event: Callable[[str, str], None]) -> None:
        self.cfg = cfg
        self.on_sample, self.on_event = on_sample, on_event
        self.dt_s = 1.0 / cfg.rate_hz
        self.c = dict(syncs=0, rpdo_tx=0, samples=0, incomplete_samples=0, tpdo_bad_length=0,
                      foreign_syncs=0, emcy=0, drive_heartbeat_lost=0, lockstep_timeouts=0,
                      overruns=0, bus_errors=0)
        self.network: canopen.Network | None = None
        self.bus: CountingBus | None = None
        self.node: Node402 | None = None
        self.passive = False          # a fault: command zero torque until configure
        self.passive_why = ""
        self.started = False          # the drive is enabled and publishing samples
        self.answered = -1            # the sample the newest command sent answers
        self.k = -1                   # the newest sample
        self.rated_n = 0.0
        self.inc_m = 0.0
        self.ka_n = 0.0
        self._cw = 0
        self._cw_sent = -1
        self._pm = 0
        self._tx_lock = threading.Lock()
        self._answer = threading.Event()
        self._cycling = False
        self._thread: threading.Thread | None = None
        self._hb_task = None
        self._last_drive_hb = 0.0
        self._parts: list = [None] * N_TPDO
        self._sets = 0                # complete TPDO sets received (samples or not)
        self._free_run = False        # lockstep off while the drive is being disabled
        self._sample_due = 0          # lockstep: the set the last SYNC asks for
        #: called once when the bus is gone (a send failed, the notifier failed)
        self.on_bus_lost: Callable[[str], None] | None = None
        #: lockstep: called before each SYNC once the drive runs (the readers' flush)
        self.before_sync: Callable[[], None] | None = None
        self._k_hi = 0
        self._n_tpdo = N_TPDO if cfg.state_block else 3

    # ------------------------------------------------------------------ bus
    def open(self) -> None:
        cfg = self.cfg
        try:
            raw = can.Bus(**bus_kwargs(cfg.interface, cfg.channel, cfg.bitrate,
                                       parse_bus_options(cfg.bus_options)))
        except (can.CanError, OSError, ValueError, TimeoutError) as exc:
            raise LinkError(f"bus {cfg.interface} {cfg.channel}: {exc}") from None
        self.bus = CountingBus(raw)
        self.network = canopen.Network(self.bus)
        self.network.listeners.append(BusErrorWatch(self._on_bus_error))
        self.network.connect()
        try:
            self.node = Node402(cfg.node_id, cfg.eds)
        except Exception as exc:
            raise LinkError(f"EDS {cfg.eds!r}: {exc}") from None
        self.node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout_s
        self.network.add_node(self.node)
        self.network.subscribe(0x80, self._on_foreign_sync)
        self.node.emcy.add_callback(self._on_emcy)
        self.node.nmt.add_heartbeat_callback(self._on_drive_heartbeat)
        self._hb_task = self.network.send_periodic(0x700 + cfg.host_node_id, [0x05],
                                                   cfg.heartbeat_ms * 1e-3)

    def close(self) -> None:
        self._stop_cycle()
        if self._hb_task is not None:
            self._hb_task.stop()
            self._hb_task = None
        if self.network is not None:
            # let the bus take the last frames sent (the receiver reads them) before the
            # socket closes: a TCP socket closed with frames of the others still unread
            # resets the connection, and the peer may then drop what it had not read yet
            time.sleep(0.05)
            try:
                self.network.disconnect()
            except Exception:
                pass
            self.network = None

    def _on_bus_error(self, exc: Exception) -> None:
        self.c["bus_errors"] += 1
        first = self.c["bus_errors"] == 1
        text = (str(exc).strip().splitlines() or [""])[0].strip()
        why = f"bus lost: {type(exc).__name__}: {text}"
        self._go_passive(why)
        if first and self.on_bus_lost is not None:
            self.on_bus_lost(why)

    # ------------------------------------------------------------------ bring-up
    def _sdo(self, what: str, fn):
        try:
            return fn()
        except canopen.SdoCommunicationError as exc:
            raise LinkError(f"drive {self.cfg.node_id} does not answer SDO ({what}): "
                            f"{exc}") from None
        except canopen.SdoAbortedError as exc:
            raise LinkError(f"drive {self.cfg.node_id} refused {what}: {exc}") from None

    def configure(self, ka_n: float) -> dict:
        """Pre-operational, checks, SDO writes, PDO mapping (see the module). ``ka_n``:
        the force at u = 1 [N]. Returns the identity read. Raises LinkError."""
        cfg, node = self.cfg, self.node
        self._stop_cycle()
        self.ka_n = float(ka_n)
        node.nmt.state = "PRE-OPERATIONAL"
        sdo = node.sdo
        ident = {name: self._sdo(f"identity 0x1018:{i}", lambda i=i: sdo[0x1018][i].raw)
                 for i, name in ((1, "vendor_id"), (2, "product_code"), (3, "revision"),
                                 (4, "serial"))}
        for key in ("vendor_id", "product_code", "revision"):
            want = getattr(cfg, key)
            if want and ident[key] != want:
                raise LinkError(f"drive {cfg.node_id}: identity mismatch, 0x1018 {key} is "
                                f"0x{ident[key]:08X}, expected 0x{want:08X}")
        modes = self._sdo("supported drive modes 0x6502", lambda: sdo[0x6502].raw)
        if not modes & CST_SUPPORTED:
            raise LinkError(f"drive {cfg.node_id}: no cyclic synchronous torque in 0x6502 "
                            f"(supported modes 0x{modes:08X}, bit 9 clear)")
        sw = self._sdo("statusword 0x6041", lambda: sdo[0x6041].raw)
        if sw & 0x4F == 0x08:                     # FAULT: reset only on this configure
            self.on_event("WARN", f"drive {cfg.node_id} in FAULT (error code 0x"
                                  f"{self._sdo('0x603F', lambda: sdo[0x603F].raw):04X}): "
                                  "fault reset")
            self._sdo("controlword 0x6040", lambda: sdo[0x6040].__setattr__("raw", 0x00))
            self._sdo("controlword 0x6040", lambda: sdo[0x6040].__setattr__("raw", 0x80))
        self._sdo("mode 0x6060 = 10", lambda: sdo[0x6060].__setattr__("raw", CST))
        self._sdo("abort option 0x6007",
                  lambda: sdo[0x6007].__setattr__("raw", cfg.abort_option))
        self._sdo("max torque 0x6072",
                  lambda: sdo[0x6072].__setattr__("raw", cfg.max_torque_pm))
        self._sdo("producer heartbeat 0x1017",
                  lambda: sdo[0x1017].__setattr__("raw", cfg.drive_heartbeat_ms))
        self._sdo("consumer heartbeat 0x1016", lambda: sdo[0x1016][1].__setattr__(
            "raw", (cfg.host_node_id << 16) | cfg.consumer_ms))
        self.rated_n = self._sdo("rated torque 0x6076", lambda: sdo[0x6076].raw) * 1e-3
        self.inc_m = self._sdo("position increment 0x2111", lambda: sdo[0x2111].raw) * 1e-9
        if self.rated_n <= 0 or self.inc_m <= 0:
            raise LinkError(f"drive {cfg.node_id}: rated torque 0x6076 and position "
                            "increment 0x2111 must be > 0")
        self._sdo("PDO mapping", self._map_pdos)
        node.setup_402_state_machine(read_pdos=False)
        # every TPDO is checked here first; p402's own callback (the statusword) sees only
        # TPDO 1, which holds it, and only of the right length (it would raise on a short
        # one); on the others it would decode every mapped object for nothing, 1000 times
        # a second
        for i in range(self._n_tpdo):
            m = node.tpdo[i + 1]
            theirs = () if i else tuple(dict.fromkeys(
                cb for cb in m.callbacks if not getattr(cb, "seat_link", False)))
            m.callbacks.clear()

            def checked(m, i=i, theirs=theirs) -> None:
                self._on_tpdo(i, m, theirs)
            checked.seat_link = True
            m.add_callback(checked)
        self.passive, self.passive_why = False, ""
        self.started = self._free_run = False
        self.k = self.answered = -1
        self._cw, self._pm = node.rpdo_pointers[0x6040], node.rpdo_pointers[0x6071]
        self._j = node.rpdo[1][0x2112]
        self._cw.raw = 0
        self._pm.raw = 0
        self._j.raw = 0
        return ident

    def _map_pdos(self) -> None:
        node = self.node
        node.rpdo.read(from_od=True)
        node.tpdo.read(from_od=True)
        r = node.rpdo[1]
        r.clear()
        for idx, sub, bits in RPDO_LAYOUT:
            r.add_variable(idx, sub, bits)
        r.trans_type, r.enabled = 1, True
        r.save()
        for i, layout in enumerate(TPDO_LAYOUT):
            t = node.tpdo[i + 1]
            t.clear()
            for idx, sub, bits in layout:
                t.add_variable(idx, sub, bits)
            t.trans_type, t.enabled = 1, i < self._n_tpdo
            t.save()

    def activate(self) -> None:
        """NMT operational, the SYNC cycle, Shutdown, Switch on. Raises LinkError."""
        node = self.node
        node.nmt.state = "OPERATIONAL"
        self._start_cycle()
        self._transition("READY TO SWITCH ON")
        self._transition("SWITCHED ON")

    def enable(self) -> None:
        """Enable operation; the drive starts sample 0 at the next SYNC."""
        self._transition("OPERATION ENABLED")

    def deactivate(self) -> None:
        """Zero torque, then Disable operation (SWITCHED ON)."""
        self._free_run = True
        self.send_torque(self.k, 0)
        try:
            self._transition("SWITCHED ON")
        finally:
            self.started = False

    def cleanup(self) -> None:
        """NMT stop (the drive's PDOs end; its heartbeat goes on)."""
        self._stop_cycle()
        if self.node is not None and self.network is not None:
            self.node.nmt.state = "STOPPED"

    def _transition(self, state: str) -> None:
        try:
            self.node.state = state
        except (RuntimeError, ValueError) as exc:
            raise LinkError(f"drive {self.cfg.node_id}: {state} not reached ({exc}); "
                            f"statusword 0x{self.node.statusword:04X}") from None

    # ------------------------------------------------------------------ the cycle
    def _start_cycle(self) -> None:
        if self._thread is None:
            self._cycling = True
            self._thread = threading.Thread(target=self._cycle, name="canopen_sync",
                                            daemon=True)
            self._thread.start()

    def _stop_cycle(self) -> None:
        self._cycling = False
        self._answer.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=2.0)
        self._thread = None

    def _cycle(self) -> None:
        dt_ns = int(round(self.dt_s * 1e9))
        t0 = time.monotonic_ns()
        n = 0
        sync = self.network.sync
        lockstep = self.cfg.lockstep
        while self._cycling:
            if lockstep:
                self._lockstep_wait()
            else:
                _now, steps = wait_for_deadline(t0 + (n + 1) * dt_ns, dt_ns)
                if steps > 1:
                    self.c["overruns"] += 1
                    n += steps - 1
            n += 1
            if n % 10 == 0:
                self.check_drive_heartbeat(time.monotonic())
            if not self._cycling:
                break
            if self.before_sync is not None and lockstep and self.started:
                self.before_sync()
            try:
                with self._tx_lock:
                    if self._cw.raw != self._cw_sent:       # a state change of p402
                        self._cw_sent = self._cw.raw
                        self.node.rpdo[1].transmit()
                        self.c["rpdo_tx"] += 1
                    self._sample_due = self._sets + 1
                    sync.transmit()
                self.c["syncs"] += 1
            except can.CanError as exc:
                self._on_bus_error(exc)
                time.sleep(0.01)

    def _lockstep_wait(self) -> None:
        """Lockstep: the next SYNC once the TPDOs of the last one have come (before the
        drive is enabled at most ``_BRINGUP_SET_WAIT_S``: the bring-up needs the TPDOs of a
        few SYNCs, and the one that starts sample 0 must be answered before the next) and,
        once the drive runs, the controller has answered the newest sample."""
        if not self.started:
            end = time.monotonic() + _BRINGUP_SET_WAIT_S
            while self._cycling and self._sets < self._sample_due and time.monotonic() < end:
                self._answer.wait(0.001)
                self._answer.clear()
            time.sleep(self.dt_s)         # the bring-up's SYNCs at most at the cycle rate
            if not self.started:
                return
        end = time.monotonic() + self.cfg.lockstep_wait_s
        while self._cycling and not self.passive and not self._free_run and (
                self._sets < self._sample_due or self.answered < self.k):
            self._answer.wait(0.05)
            self._answer.clear()
            now = time.monotonic()
            self.check_drive_heartbeat(now)
            if now > end:
                self.c["lockstep_timeouts"] += 1
                break

    def send_torque(self, j: int, pm: int) -> None:
        """RPDO 1 now: target torque ``pm`` [per mille of 0x6076] answering sample ``j``
        (zero while :attr:`passive`)."""
        if self.passive:
            pm = 0
        with self._tx_lock:
            self._pm.raw = pm
            self._j.raw = max(j, 0) & 0xFFFF
            self._cw_sent = self._cw.raw
            try:
                self.node.rpdo[1].transmit()
                self.c["rpdo_tx"] += 1
            except can.CanError as exc:
                self._on_bus_error(exc)
        if j > self.answered:
            self.answered = j
        self._answer.set()

    def command(self, j: int, u: float) -> int:
        """Send u [-] (force k_a u) answering sample ``j``; returns the per mille sent."""
        pm = int(round(u * self.ka_n / self.rated_n * 1e3))
        pm = max(-self.cfg.max_torque_pm, min(self.cfg.max_torque_pm, pm))
        self.send_torque(j, pm)
        return pm

    # ------------------------------------------------------------------ frames in
    def _on_tpdo(self, i: int, m, theirs: tuple = ()) -> None:
        data = m.data
        if len(data) != struct.calcsize(_FMT[i]):
            self.c["tpdo_bad_length"] += 1
            if self.c["tpdo_bad_length"] == 1:
                self._go_passive(f"TPDO {i + 1} of {len(data)} bytes (expected "
                                 f"{struct.calcsize(_FMT[i])})")
            return
        for cb in theirs:
            cb(m)
        if i == 0:
            if self._parts[0] is not None:
                self.c["incomplete_samples"] += 1
            self._parts = [None] * N_TPDO
        elif self._parts[0] is None:
            return
        self._parts[i] = struct.unpack(_FMT[i], data)
        if i == self._n_tpdo - 1:
            self._assemble()

    def _assemble(self) -> None:
        p = self._parts
        self._parts = [None] * N_TPDO
        sw, fa_pm, demand_pm, k16 = p[0]
        enabled = sw & 0x6F == 0x27
        if not self.started:
            if not enabled:
                self._sets += 1
                self._answer.set()
                return
            self.started = True
            self._k_hi = 0
            k = 0
        else:
            k = (self.k & ~0xFFFF) | k16
            if k < self.k - 0x8000:
                k += 0x10000
        self.k = k
        self._sets += 1               # after k and started: the lockstep SYNC waits on both
        self._answer.set()
        self.c["samples"] += 1
        pos, vel = p[1]
        seat, floor = p[2]
        state = tyre = None
        if self._n_tpdo == N_TPDO:
            state = tuple(v[0] for v in p[3:10])
            tyre = p[10][0]
        self.on_sample(Sample(k, sw, fa_pm * self.rated_n * 1e-3,
                              demand_pm * (self.rated_n * 1e-3 / self.ka_n), pos * self.inc_m,
                              vel * self.inc_m, seat, floor, state,
                              math.nan if tyre is None else tyre))

    def _on_foreign_sync(self, can_id: int, data: bytes, ts: float) -> None:
        self.c["foreign_syncs"] += 1
        if self.c["foreign_syncs"] == 1:
            self._go_passive("a second SYNC producer is on the bus")

    def _on_emcy(self, err) -> None:
        self.c["emcy"] += 1
        if err.code == 0:
            self.on_event("WARN", f"drive {self.cfg.node_id}: EMCY error reset")
            return
        self._go_passive(f"EMCY 0x{err.code:04X} ({err.get_desc() or 'unknown'}), error "
                         f"register 0x{err.register:02X}")

    def _on_drive_heartbeat(self, state: int) -> None:
        self._last_drive_hb = time.monotonic()

    def check_drive_heartbeat(self, now: float) -> None:
        """Called periodically by the node: the drive's heartbeat lost?"""
        if self._last_drive_hb and now - self._last_drive_hb > self.cfg.drive_timeout_ms * 1e-3:
            if not self.passive or "heartbeat" not in self.passive_why:
                self.c["drive_heartbeat_lost"] += 1
                self._go_passive(f"heartbeat of drive {self.cfg.node_id} lost for "
                                 f"{(now - self._last_drive_hb) * 1e3:.0f} ms")

    def _go_passive(self, why: str) -> None:
        first = not self.passive
        self.passive, self.passive_why = True, why
        self.on_event("ERROR", f"{why}: commanding zero torque")
        if first and self._pm and self.network is not None:
            try:
                self.send_torque(self.k, 0)
            except Exception:
                pass

"""An emulated CiA 402 servo drive with the seat behind it: ``python -m seat_canopen.drive``.

A separate process with no ROS: a :class:`canopen.LocalNode` with the repo's EDS
(``eds/seat_drive.eds``) on an unmodified python-can bus (the hub's socketcand or slcan
port, or a real ``socketcan can0``). What it implements:

* the NMT slave, SDO server and heartbeat producer (0x1017) of canopen's LocalNode;
* the CiA 402 power state machine (:mod:`.cia402`), cyclic synchronous torque only
  (0x6502 bit 9; writing any other mode to 0x6060 is refused with SDO abort 0x06090030);
* the cycle, on SYNC (the host's clock): the RPDO received since the previous SYNC
  (controlword 0x6040, target torque 0x6071 in per mille of the rated force 0x6076, and
  0x2112, the sample it answers: the simulator's device rules then decide fresh, held or
  passive exactly as the simulator does) is actuated at the next SYNC, over which the plant
  steps once (``seat_sim.device.SeatDevice``: the simulator's rules, exact-ZOH kernel and
  actuator lag of eq. 4); the synchronous TPDOs
  then carry the new sample. The plant starts (sample 0, at rest on the road) at the first
  SYNC in OPERATION ENABLED; after that it steps on every SYNC, with torque 0 whenever the
  drive is not enabled. So the drive is in lockstep with the host by construction: the next
  step happens only on the next SYNC;
* its own protection: the heartbeat consumer (0x1016): once the host's heartbeat has been
  seen, silence for longer than the consumer time triggers the abort connection option
  (0x6007: 1 fault, 2 disable voltage, 3 quick stop), torque 0 at once, EMCY 0x8130; the RPDO
  deadline (``--watchdog-ms``, the device rules' fail-passive timeout in SYNC periods):
  torque 0 while no RPDO has come for that long; an RPDO of the wrong length is refused
  (EMCY 0x8210); ``--fault-at-s`` raises a drive fault (EMCY 0x4310) at that device time;
* the accelerometers as manufacturer objects of the drive (0x2120 seat, 0x2121 floor,
  REAL32, m/s^2 with gravity, REP 145), the stroke as the position actual value 0x6064 in
  increments of 0x2111 nm, and, unless ``--no-state``, the emulator's plant state block
  0x2130 (7 states and the dynamic tyre force, REAL64: the recorded states are the
  drive's own, to the bit) in TPDOs 4-11.

Its record (``--record FILE.json``, written at exit): per step the command u applied [-],
the rules' reason code and the CiA 402 state, plus every event (trip, fault, EMCY) with
the wall time. Exit codes: 0 on SIGINT/SIGTERM; 2 bad arguments; 4 the bus went away.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from road_profile.csv_road import MeasuredRoad
from road_profile.events import parse_event
from road_profile.synthesis import RoadSpec, SyntheticRoad
from road_profile.timebase import road_time_series
from seat_sim.device import SeatDevice
from seat_sim.kernels import warm_up
from seat_sim.model import FA
from seat_sim.params import PARAM_UNITS, TABLE1

from .bus import (BusErrorWatch, CountingBus, bus_kwargs, parse_bus_options,
                  set_rt_priority)
from .cia402 import CW_FAULT_RESET, SW_DEADLINE, SW_HELD, State, next_state, statusword

__all__ = ["DriveConfig", "Drive", "EDS_PATH", "parse_args", "main"]

EDS_PATH = str(Path(__file__).with_name("eds") / "seat_drive.eds")
CST = 10
EMCY_HEARTBEAT = 0x8130
EMCY_PDO_LENGTH = 0x8210
EMCY_DRIVE_FAULT = 0x4310
_ROAD_CHUNK = 100
_HB_ACTIONS = {1: State.FAULT, 2: State.SWITCH_ON_DISABLED, 3: State.QUICK_STOP}


@dataclass
class DriveConfig:
    """One emulated drive (SI units unless named otherwise)."""

    interface: str = "socketcand"
    channel: str = "can0"
    bitrate: int = 1000000
    bus_options: str = ""              # KEY=VALUE,... for can.Bus (host=, port=, tcp_tune=)
    node_id: int = 3
    eds: str = EDS_PATH
    rate_hz: float = 1000.0            # the cycle the host's SYNC keeps [Hz] (0x1006)
    watchdog_ms: float = 10.0          # RPDO deadline: torque 0 after this long [ms]
    road_class: str = "B"
    seed: int = 0
    speed_kmh: float = 100.0
    road_csv: str = ""
    road_events: tuple = ()
    plant: dict = field(default_factory=dict)
    state_block: bool = True
    fault_at_s: float = 0.0            # a drive fault (EMCY) at this device time, 0 = none
    record: str = ""
    rt_priority: int = 0               # SCHED_FIFO priority of the drive's threads, 0 = off


def _log(msg: str) -> None:
    print(f"drive: {msg}", flush=True)


class Drive:
    """The drive: node, state machine, plant, protection and record (see the module)."""

    def __init__(self, cfg: DriveConfig) -> None:
        self.cfg = cfg
        if not 1 <= cfg.node_id <= 127:
            raise ValueError(f"--node-id must be 1..127, got {cfg.node_id}")
        if not (math.isfinite(cfg.rate_hz) and 10.0 <= cfg.rate_hz <= 10000.0):
            raise ValueError(f"--rate-hz must be in [10, 10000] Hz, got {cfg.rate_hz!r}")
        if not (math.isfinite(cfg.watchdog_ms) and cfg.watchdog_ms > 0):
            raise ValueError(f"--watchdog-ms must be > 0 ms, got {cfg.watchdog_ms!r}")
        self.params = TABLE1.with_(**cfg.plant)
        self.dt_s = 1.0 / cfg.rate_hz
        self.wd_steps = max(1, int(round(cfg.watchdog_ms * 1e-3 / self.dt_s)))
        self.node = canopen.LocalNode(cfg.node_id, cfg.eds)
        sdo = self.node.sdo
        self.rated_n = sdo[0x6076].raw * 1e-3          # rated force [N] (0x6076 in mN)
        self.inc_m = sdo[0x2111].raw * 1e-9            # position increment [m]
        self.pm_to_u = self.rated_n * 1e-3 / self.params.ka   # per mille -> u [-]
        u_limit = min(1.0, sdo[0x6072].raw * self.pm_to_u)
        self.device = SeatDevice(self.params, self.dt_s, self.wd_steps, u_limit=u_limit)
        self.rules = self.device.rules
        if cfg.road_csv:
            self.road = MeasuredRoad.from_csv(cfg.road_csv, events=cfg.road_events)
        else:
            self.road = SyntheticRoad(RoadSpec(cfg.road_class, cfg.seed, events=cfg.road_events))
        self._road = np.zeros(0)
        self._road_k0 = 0
        self.lock = threading.RLock()
        self.state = State.SWITCH_ON_DISABLED
        self.cw = 0
        self.mode = 0
        self.started = False
        self.k = 0
        self.fault_code = 0
        self.error_register = 0
        self.hb_time_s = 0.0
        self.hb_node = 0
        self.last_hb = 0.0
        self.hb_tripped = False
        self._rpdo_new = False
        self._last_pm = 0
        self.bus_error = ""
        self.running = True
        self.c = self.device.counters
        self.c.update(syncs=0, rpdo_rx=0, rpdo_bad_length=0, tpdo_tx=0, emcy_tx=0,
                      heartbeat_rx=0, heartbeat_trips=0, mode_refused=0)
        self.rec_u: list[float] = []
        self.rec_why: list[int] = []
        self.rec_state: list[str] = []
        self.events: list[dict] = []
        self.tpdos: list = []
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        self.network = canopen.Network()
        self.bus: CountingBus | None = None

    # ------------------------------------------------------------------ road
    def zeta(self, k: int) -> float:
        """Road elevation under the tyre at sample k [m]."""
        i = k - self._road_k0
        if not 0 <= i < self._road.shape[0]:
            self._road = road_time_series(self.road, self.cfg.speed_kmh, self.dt_s,
                                          _ROAD_CHUNK, start_index=k)
            self._road_k0, i = k, 0
        return float(self._road[i])

    # ------------------------------------------------------------------ bus
    def connect(self) -> None:
        cfg = self.cfg
        self.network.listeners.append(BusErrorWatch(self._on_bus_error))
        self.bus = CountingBus(can.Bus(**bus_kwargs(cfg.interface, cfg.channel, cfg.bitrate,
                                                    parse_bus_options(cfg.bus_options))))
        self.network.bus = self.bus
        self.network.connect()
        self.network.add_node(self.node)
        self.node.tpdo.read(from_od=True)
        self.node.rpdo.read(from_od=True)
        self.tpdos = [self.node.tpdo[i] for i in range(1, 12)]
        self.network.subscribe(0x80, self._on_sync)
        self.network.subscribe(self.node.rpdo[1].cob_id, self._on_rpdo)
        self.node.nmt.state = "PRE-OPERATIONAL"     # boot-up message, then pre-operational

    def _on_bus_error(self, exc: Exception) -> None:
        self.bus_error = f"{type(exc).__name__}: {exc}"
        with self.lock:
            self._event("bus lost", self.bus_error)
            self._set_state(State.SWITCH_ON_DISABLED)
        self.running = False

    # ------------------------------------------------------------------ OD access
    def _on_write(self, index: int, subindex: int, od, data: bytes) -> None:
        with self.lock:
            if index == 0x6060:
                mode = struct.unpack("<b", data)[0]
                if mode != CST:
                    self.c["mode_refused"] += 1
                    raise SdoAbortedError(0x06090030)   # value range exceeded
                self.mode = mode
            elif index == 0x6040:
                self._controlword(struct.unpack("<H", data)[0])
            elif index == 0x1016 and subindex == 1:
                v = struct.unpack("<I", data)[0]
                self.hb_node, self.hb_time_s = (v >> 16) & 0x7F, (v & 0xFFFF) * 1e-3
                if self.hb_time_s > 0:
                    self.network.subscribe(0x700 + self.hb_node, self._on_heartbeat)

    def _on_read(self, index: int, subindex: int, od):
        if index == 0x6041:
            return self._statusword()
        if index == 0x6061:
            return self.mode
        if index == 0x603F:
            return self.fault_code
        if index == 0x1001:
            return self.error_register
        return None

    # ------------------------------------------------------------------ state machine
    def _set_state(self, new: str) -> None:
        if new != self.state:
            self._event("state", f"{self.state} -> {new}")
            self.state = new

    def _controlword(self, cw: int) -> None:
        new = next_state(self.state, cw, self.cw)
        if new == State.ENABLED and self.mode != CST:
            new = self.state                     # no mode of operation: cannot enable
        if self.state == State.FAULT and new != State.FAULT:
            self.fault_code = self.error_register = 0
            self.node.emcy.reset()
            self.hb_tripped = False
        self.cw = cw
        self._set_state(new)

    def _statusword(self, extra: int = 0) -> int:
        return statusword(self.state, self.mode == CST, extra)

    def _fault(self, code: int, register: int, why: str) -> None:
        self.fault_code, self.error_register = code, register
        self._set_state(State.FAULT)
        self.node.emcy.send(code, register)
        self.c["emcy_tx"] += 1
        self._event("emcy", f"0x{code:04X} register 0x{register:02X}: {why}")

    def _event(self, kind: str, detail: str) -> None:
        self.events.append(dict(t_s=time.time(), k=self.k, kind=kind, detail=detail))
        _log(f"{kind} at sample {self.k}: {detail}")

    # ------------------------------------------------------------------ frames in
    def _on_heartbeat(self, can_id: int, data: bytes, ts: float) -> None:
        self.c["heartbeat_rx"] += 1
        self.last_hb = time.monotonic()
        if self.hb_tripped:          # the host is back: the consumer watches it again (the
            self.hb_tripped = False  # drive stays where the trip put it until commanded)

    def _on_rpdo(self, can_id: int, data: bytes, ts: float) -> None:
        with self.lock:
            if self.node.nmt.state != "OPERATIONAL":
                return
            self.c["rpdo_rx"] += 1
            if len(data) != 6:
                self.c["rpdo_bad_length"] += 1
                if self.c["rpdo_bad_length"] == 1 or self.c["rpdo_bad_length"] % 1000 == 0:
                    self.node.emcy.send(EMCY_PDO_LENGTH, 0x10)
                    self.c["emcy_tx"] += 1
                    self._event("emcy", f"0x{EMCY_PDO_LENGTH:04X}: RPDO of {len(data)} bytes")
                return
            cw, pm, j16 = struct.unpack("<HhH", data)
            if cw != self.cw:
                self._controlword(cw)
            self._last_pm = pm
            if self.started and self.state == State.ENABLED:
                k = self.k                  # the sample it answers, from its low 16 bits
                j = (k & ~0xFFFF) | j16
                if j > k:
                    j -= 0x10000
                self.rules.offer(j, pm * self.pm_to_u, k)

    def check_heartbeat(self, now: float) -> None:
        """The heartbeat consumer (called every millisecond and at each SYNC)."""
        if self.hb_time_s <= 0 or not self.last_hb or self.hb_tripped:
            return
        age = now - self.last_hb
        if age <= self.hb_time_s:
            return
        with self.lock:
            self.hb_tripped = True
            self.c["heartbeat_trips"] += 1
            opt = int(self.node.sdo[0x6007].raw)
            self._event("heartbeat lost", f"host node {self.hb_node} silent {age * 1e3:.1f} ms "
                        f"(consumer time {self.hb_time_s * 1e3:g} ms): abort connection "
                        f"option {opt}, torque 0")
            self.events[-1]["age_s"] = age
            if opt == 1:
                self._fault(EMCY_HEARTBEAT, 0x11, "heartbeat of the host lost")
            elif opt in _HB_ACTIONS and self.state in (State.ENABLED, State.QUICK_STOP,
                                                       State.SWITCHED_ON, State.READY):
                self._set_state(_HB_ACTIONS[opt])
                self.node.emcy.send(EMCY_HEARTBEAT, 0x11)
                self.c["emcy_tx"] += 1

    def _on_sync(self, can_id: int, data: bytes, ts: float) -> None:
        with self.lock:
            self.c["syncs"] += 1
            if self.node.nmt.state != "OPERATIONAL":     # PDOs only when operational
                return
            self.check_heartbeat(time.monotonic())
            extra = 0
            if not self.started:
                if self.state == State.ENABLED:
                    self.started = True
                    self.k = 0
                    self.device.start(self.zeta(0))
                    self.rules.restart(0)
                    self._event("start", "operation enabled: sample 0, plant at rest")
            else:
                k = self.k
                if self.cfg.fault_at_s > 0 and k * self.dt_s >= self.cfg.fault_at_s \
                        and self.state != State.FAULT and not any(
                            e["kind"] == "emcy" and "drive fault" in e["detail"]
                            for e in self.events):
                    self._fault(EMCY_DRIVE_FAULT, 0x09, "drive fault (excess temperature)")
                u, why, _age = self.device.step(k, self.zeta(k),
                                                inactive=self.state != State.ENABLED)
                self.k = k + 1
                self.rec_u.append(u)
                self.rec_why.append(why)
                self.rec_state.append(self.state)
                if why != 0:
                    extra |= SW_HELD
                if self.rules.timed_out:
                    extra |= SW_DEADLINE
                self._applied_pm = int(round(u / self.pm_to_u))
            self._send_tpdos(self._statusword(extra))

    def _send_tpdos(self, sw: int) -> None:
        d = self.device
        x = d.x
        z = self.zeta(self.k)
        seat, floor, stroke, tyre = d.sample(z)
        fa_pm = int(round(float(x[FA]) / self.rated_n * 1e3))
        fa_pm = max(-32767, min(32767, fa_pm))
        demand = getattr(self, "_applied_pm", 0) if self.started else 0
        send = self.network.send_message
        t = self.tpdos
        send(t[0].cob_id, struct.pack("<HhhH", sw, fa_pm, demand, self.k & 0xFFFF))
        send(t[1].cob_id, struct.pack("<ii", int(round(stroke / self.inc_m)),
                                      int(round((x[1] - x[3]) / self.inc_m))))
        send(t[2].cob_id, struct.pack("<ff", seat, floor))
        n = 3
        if self.cfg.state_block:
            v = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], tyre)
            for i in range(8):
                send(t[3 + i].cob_id, struct.pack("<d", v[i]))
            n += 8
        self.c["tpdo_tx"] += n

    # ------------------------------------------------------------------ run
    def run(self) -> int:
        why = set_rt_priority(self.cfg.rt_priority)      # before the bus threads start
        if why:
            _log(why)
        warm_up()
        self.zeta(0)
        self.device.start(self.zeta(0))
        self.connect()
        _log(f"node {self.cfg.node_id} on {self.cfg.interface} {self.cfg.channel}: "
             f"EDS {os.path.basename(self.cfg.eds)}, rated force {self.rated_n:g} N, "
             f"RPDO deadline {self.wd_steps} cycles, road {self.road.describe()} at "
             f"{self.cfg.speed_kmh:g} km/h, state block {'on' if self.cfg.state_block else 'off'}")
        _log("ready")
        try:
            while self.running:
                time.sleep(0.001)
                self.check_heartbeat(time.monotonic())
                if self.bus.tx_errors and not self.bus_error:   # its heartbeat cannot go out
                    self._on_bus_error(can.CanOperationError(self.bus.last_error))
        finally:
            self.close()
        return 4 if self.bus_error else 0

    def summary(self) -> dict:
        return dict(self.c, sample=self.k, state=self.state, rated_force_n=self.rated_n,
                    bus_error=self.bus_error)

    def write_record(self, path: str) -> None:
        with self.lock:
            rec = dict(dt_s=self.dt_s, u=self.rec_u, why=self.rec_why, state=self.rec_state,
                       events=self.events, counters=self.summary(),
                       watchdog_steps=self.wd_steps, heartbeat_time_s=self.hb_time_s)
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(rec, fh)
        os.replace(tmp, path)

    def close(self) -> None:
        _log("summary " + json.dumps(self.summary(), sort_keys=True))
        if self.cfg.record:
            self.write_record(self.cfg.record)
        try:
            self.node.nmt.stop_heartbeat()
        except Exception:
            pass
        try:
            self.network.disconnect()
        except Exception:
            pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        print(f"ERROR: drive: {message}", file=sys.stderr, flush=True)
        raise SystemExit(2)


def _plant_item(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or name not in PARAM_UNITS:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected NAME=VALUE with NAME one of {', '.join(PARAM_UNITS)}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE must be a number") from None


def _event_item(text: str):
    try:
        return parse_event(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_args(argv: list[str] | None = None) -> DriveConfig:
    """Command line -> :class:`DriveConfig` (``--help`` lists every option)."""
    d = DriveConfig()
    p = _Parser(prog="python -m seat_canopen.drive",
                description="Emulated CiA 402 seat drive on canopen.LocalNode (no ROS).")
    a = p.add_argument
    a("--interface", default=d.interface, help="python-can interface [socketcand]")
    a("--channel", default=d.channel, help="python-can channel [can0]")
    a("--bitrate", type=int, default=d.bitrate, help="bit/s [1000000]")
    a("--bus-options", default=d.bus_options,
      help="more can.Bus arguments, KEY=VALUE,... (socketcand: host=,port=,tcp_tune=)")
    a("--node-id", type=int, default=d.node_id, help="CANopen node id [3]")
    a("--eds", default=d.eds, help="the drive's EDS [seat_canopen/eds/seat_drive.eds]")
    a("--rate-hz", type=float, default=d.rate_hz, help="SYNC rate the plant steps at [1000]")
    a("--watchdog-ms", type=float, default=d.watchdog_ms, help="RPDO deadline in ms [10]")
    a("--road-class", default=d.road_class)
    a("--seed", type=int, default=d.seed)
    a("--speed", dest="speed_kmh", type=float, default=d.speed_kmh, help="km/h [100]")
    a("--road-csv", default=d.road_csv)
    a("--road-event", dest="road_events", type=_event_item, action="append", default=[],
      metavar="SPEC")
    a("--plant", type=_plant_item, action="append", default=[], metavar="NAME=VALUE")
    a("--no-state", dest="state_block", action="store_false",
      help="do not send the plant state (TPDOs 4-11 disabled), as a real seat")
    a("--fault-at-s", type=float, default=d.fault_at_s,
      help="raise a drive fault (EMCY 0x4310) at this device time, s [0: never]")
    a("--record", default=d.record, help="write the drive's record to this JSON file")
    a("--rt-priority", type=int, default=d.rt_priority,
      help="SCHED_FIFO priority of the drive (a drive is its own real-time device), 0 = off")
    ns = p.parse_args(argv)
    v = vars(ns)
    v["plant"] = dict(v["plant"])
    v["road_events"] = tuple(v["road_events"])
    return DriveConfig(**v)


def main(argv: list[str] | None = None) -> int:
    cfg = parse_args(argv)
    try:
        drive = Drive(cfg)
    except (ValueError, OSError, KeyError) as exc:
        print(f"ERROR: drive: {exc}", file=sys.stderr, flush=True)
        return 2

    def _stop(*_):
        drive.running = False

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        return drive.run()
    except (can.CanError, OSError, ValueError) as exc:
        print(f"ERROR: drive: bus {cfg.interface} {cfg.channel}: {exc}", file=sys.stderr,
              flush=True)
        drive.close()
        return 4


if __name__ == "__main__":
    sys.exit(main())

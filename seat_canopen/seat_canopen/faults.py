"""The bus fault injector of the hub (no ROS): what a damaged CAN bus does to frames.

A fault is ``KIND[:PROB[:START_S[:END_S]]][:KEY=VALUE,...]``; PROB is the chance per frame
(1 = every frame), the window [START_S, END_S) counts hub time [s] (END_S 0 or absent:
forever), and the options are:

* ``id=0x181`` -- only frames with this COB-ID (repeat ``id=`` for several);
* ``ms=5`` -- ``delay``: hold the frame this long [ms];
* ``hz=2000``, ``data=0102`` -- ``babble``: the babbling node's frame rate [Hz] and payload
  (its COB-ID is ``id=``, default 0x000 NMT, the highest priority on a real bus).

Kinds: ``drop`` (the frame never reaches the others), ``delay``, ``corrupt`` (one data bit
flipped: what a receiver sees if a faulty transceiver defeats the CRC), ``truncate`` (the
last data byte removed: a PDO of the wrong length), ``duplicate`` (sent twice),
``babble`` (a node flooding the bus with one frame) and ``busoff`` (nothing on the bus in
the window: the controllers of every node are off the bus).
"""
from __future__ import annotations

import random
from dataclasses import dataclass, field

import can

__all__ = ["FaultSpec", "FaultInjector", "parse_fault", "KINDS"]

KINDS = ("drop", "delay", "corrupt", "truncate", "duplicate", "babble", "busoff")


@dataclass(frozen=True)
class FaultSpec:
    """One fault: kind, chance per frame [-], window [s], COB-ID filter, options."""

    kind: str
    prob: float = 1.0
    start_s: float = 0.0
    end_s: float = 0.0
    ids: tuple[int, ...] = ()
    delay_ms: float = 1.0
    hz: float = 1000.0
    data: bytes = b""
    text: str = field(default="", compare=False)

    def active(self, t_s: float) -> bool:
        return t_s >= self.start_s and (self.end_s <= 0 or t_s < self.end_s)

    def matches(self, msg: can.Message) -> bool:
        return not self.ids or msg.arbitration_id in self.ids


def parse_fault(text: str, offset_s: float = 0.0) -> FaultSpec:
    """``KIND[:PROB[:START_S[:END_S]]][:KEY=VALUE,...]`` -> :class:`FaultSpec`. ``offset_s``
    shifts the window (a fault added at run time counts from when it is added).

    Raises ValueError naming the bad part."""
    parts = [p for p in text.strip().split(":") if p != ""]
    if not parts or parts[0] not in KINDS:
        raise ValueError(f"fault {text!r}: kind must be one of {', '.join(KINDS)}")
    nums: list[float] = []
    opts: dict = {"ids": []}
    for part in parts[1:]:
        if "=" in part:
            for kv in part.split(","):
                k, _, v = kv.partition("=")
                try:
                    if k == "id":
                        opts["ids"].append(int(v, 0))
                    elif k == "ms":
                        opts["delay_ms"] = float(v)
                    elif k == "hz":
                        opts["hz"] = float(v)
                    elif k == "data":
                        opts["data"] = bytes.fromhex(v)
                    else:
                        raise ValueError
                except ValueError:
                    raise ValueError(f"fault {text!r}: bad option {kv!r} (id=0x181, ms=5, "
                                     "hz=2000, data=0102)") from None
        else:
            try:
                nums.append(float(part))
            except ValueError:
                raise ValueError(f"fault {text!r}: {part!r} is not a number") from None
    if len(nums) > 3:
        raise ValueError(f"fault {text!r}: at most PROB:START_S:END_S")
    prob, start, end = (nums + [1.0, 0.0, 0.0][len(nums):])[:3]
    if not 0.0 <= prob <= 1.0:
        raise ValueError(f"fault {text!r}: PROB must be in [0, 1], got {prob:g}")
    if opts.get("hz", 1.0) <= 0 or opts.get("delay_ms", 0.0) < 0:
        raise ValueError(f"fault {text!r}: hz must be > 0 and ms >= 0")
    if len(opts.get("data", b"")) > 8:
        raise ValueError(f"fault {text!r}: data is at most 8 bytes")
    return FaultSpec(parts[0], prob, start + offset_s, end + offset_s if end else 0.0,
                     tuple(opts.pop("ids")), text=text, **opts)


class FaultInjector:
    """Applies the active :class:`FaultSpec` list to each frame; counts what it did."""

    def __init__(self, specs: tuple[FaultSpec, ...] = (), seed: int = 0) -> None:
        self.rng = random.Random(seed)
        self.specs: list[FaultSpec] = []
        self.injected = {k: 0 for k in KINDS}
        self.injected["busoff_lost"] = 0
        self._next_babble: dict[int, float] = {}
        for s in specs:
            self.add(s)

    def add(self, spec: FaultSpec) -> None:
        self.specs.append(spec)

    def clear(self) -> None:
        self.specs.clear()
        self._next_babble.clear()

    def _hit(self, s: FaultSpec, msg: can.Message, t_s: float) -> bool:
        return s.active(t_s) and s.matches(msg) and (s.prob >= 1.0
                                                     or self.rng.random() < s.prob)

    def apply(self, msg: can.Message, t_s: float) -> list[tuple[float, can.Message]]:
        """The frames (delay [s], frame) that reach the bus for ``msg`` sent at ``t_s``."""
        delay = 0.0
        copies = 1
        for s in self.specs:
            k = s.kind
            if k in ("babble", "busoff") or not self._hit(s, msg, t_s):
                continue
            self.injected[k] += 1
            if k == "drop":
                return []
            if k == "delay":
                delay += s.delay_ms * 1e-3
            elif k == "duplicate":
                copies = 2
            elif k == "corrupt" and msg.dlc:
                data = bytearray(msg.data)
                bit = self.rng.randrange(8 * len(data))
                data[bit // 8] ^= 1 << (bit % 8)
                msg = _copy(msg, bytes(data))
            elif k == "truncate" and msg.dlc:
                msg = _copy(msg, bytes(msg.data[:-1]))
        return [(delay, msg if i == 0 else _copy(msg, bytes(msg.data)))
                for i in range(copies)]

    def bus_off(self, t_s: float) -> bool:
        return any(s.kind == "busoff" and s.active(t_s) for s in self.specs)

    @property
    def babbling(self) -> bool:
        return any(s.kind == "babble" for s in self.specs)

    @property
    def babble_period_s(self) -> float:
        return min((1.0 / s.hz for s in self.specs if s.kind == "babble"), default=0.05)

    def babble(self, t_s: float) -> list[can.Message]:
        """The babbling node's frames due at ``t_s`` (at most 100 at once)."""
        out = []
        for i, s in enumerate(self.specs):
            if s.kind != "babble" or not s.active(t_s):
                continue
            nxt = self._next_babble.get(i, t_s)
            n = 0
            while nxt <= t_s and n < 100:
                out.append(can.Message(arbitration_id=s.ids[0] if s.ids else 0,
                                       is_extended_id=False, data=s.data, dlc=len(s.data)))
                nxt += 1.0 / s.hz
                n += 1
            if n == 100:
                nxt = t_s + 1.0 / s.hz
            self._next_babble[i] = nxt
            self.injected["babble"] += n
        return out


def _copy(msg: can.Message, data: bytes) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, dlc=len(data), data=data)

"""Binary frame protocol between the host (ROS driver) and the seat's actuator controller.

Two versions share the header and the payloads. Every integer and float is
**little-endian**; floats are IEEE 754. A version 1 frame (no authentication, only with
``--insecure-link``) is::

    header (16 B) | payload (length B) | CRC-32 (4 B)

A version 2 frame (the default; :mod:`.secure` makes and checks its security fields) is::

    header (16 B) | payload (length B) | challenge u64 | freshness u64 | key id u32 | MAC (8 B) | CRC-32 (4 B)

with the MAC over every byte before it (header, payload, challenge, freshness, key id) and the
CRC over every byte before it (docs/hardware.md, section 4, has the reasoning).

=======  ====  ======  ================================================================
offset   size  type    field
=======  ====  ======  ================================================================
0        2     u16     magic 0x5EA7 (bytes A7 5E on the wire): sync for stream resync
2        1     u8      version (1 or 2)
3        1     u8      frame type: 1 command, 2 measurement, 3 status / heartbeat
4        2     u16     payload length [bytes] (<= :data:`MAX_PAYLOAD`)
6        2     u16     sequence number: +1 per frame sent by this sender, wraps 65535 -> 0
8        8     u64     sender's timestamp [ns] (its monotonic clock; for information)
16       n     ...     payload (layouts below)
16+n     4     u32     CRC-32 (IEEE 802.3, ``zlib.crc32``) of bytes 0 .. 16+n-1
=======  ====  ======  ================================================================

Command payload (host -> device, 16 B): ``u64 ref_sample`` (the sample counter k of the
measurement this command answers), ``u8 mode`` (0: normalised u in [-1, 1]; 1: force
setpoint [N]), ``u8 flags`` (bit 0 :data:`CMD_PASSIVE`: go passive, value ignored),
``u16 reserved`` (0), ``f32 value``.

Measurement payload (device -> host, 32 B, or 96 B with the emulator's plant-state block):
``u64 sample`` (k, +1 per device tick), ``u16 flags`` (:class:`Flag`), ``u16 faults``
(:class:`Fault`), ``f32 seat_accel_m_s2`` and ``f32 body_accel_m_s2`` (accelerometer specific
force along the vertical, positive up, **gravity included**: +9.80665 at rest),
``f32 stroke_m`` (z1 - z2), ``f32 actuator_force_n``, ``f32 applied_u`` (the normalised
command the actuator applied over the step into k). Emulator only (flag
:attr:`Flag.EMULATED`; **not measurable on real hardware**): ``f64 x[7]`` = z1, z1dot, z2,
z2dot, z3, z3dot, Fa [m, m/s, N] and ``f64 tyre_dyn_n`` (dynamic tyre force).

Status payload (both directions, 68 B in version 1, 84 B in version 2; device: its health,
~10 Hz and at once on a change; host: a heartbeat, 10 Hz, whose :attr:`Flag.HOST_READY`
starts the device): ``u64 sample``, ``u32 period_ns``, ``u16 flags``, ``u16 faults``, then 13
``u32`` counters (wrapping): watchdog_trips, frames_rx, frames_tx, crc_errors, bad_frames,
seq_lost, seq_reordered, cmd_fresh, cmd_held, passive_steps, saturated, overruns,
cmd_rejected; version 2 adds ``u64 ack_freshness``, the newest freshness value the sender
accepted from its peer in this challenge (a host that restarts continues above it), and two
``u32`` counters of refused frames: auth_failed (MAC wrong), replayed (not fresh).

Decoding checks, in order: magic, length <= MAX_PAYLOAD, complete frame, CRC, version (one
the receiver speaks), type, payload length for the type. A corrupted frame is therefore always
reported as a CRC error, and an intact frame of another protocol version as a version error.
The MAC of a version 2 frame is checked after decoding, by :mod:`.secure`. The CRC check value
of ``b"123456789"`` is 0xCBF43926 (for an embedded implementation).
"""
from __future__ import annotations

import enum
import math
import struct
import zlib
from dataclasses import dataclass
from typing import NamedTuple, Union

__all__ = [
    "MAGIC", "MAGIC_BYTES", "VERSION", "VERSION_V1", "VERSION_V2", "MAX_PAYLOAD",
    "HEADER_SIZE", "CRC_SIZE", "SEC_SIZE", "MAC_SIZE", "SecInfo",
    "FrameType", "CommandMode", "Flag", "Fault", "CMD_PASSIVE", "N_STATUS_COUNTERS",
    "Command", "Measurement", "Status", "Frame", "Payload",
    "pack", "pack_command", "pack_measurement", "pack_status", "unpack", "frame_size",
    "FrameDecoder", "DecodeCounters", "SequenceTracker", "SeqEvent", "seq_diff",
    "ProtocolError", "CrcError", "VersionError", "TruncatedFrameError",
    "UnknownFrameTypeError", "BadMagicError", "FrameLengthError", "FrameValueError",
]

MAGIC = 0x5EA7
MAGIC_BYTES = struct.pack("<H", MAGIC)
VERSION_V1 = 1      # no authentication (``--insecure-link`` only)
VERSION_V2 = 2      # freshness value and truncated MAC on every frame (the default)
VERSION = VERSION_V2
#: Largest payload accepted [bytes]; bounds how long a garbage header can stall a stream.
MAX_PAYLOAD = 240
SEQ_MODULO = 1 << 16

_HEADER = struct.Struct("<HBBHHQ")
_CRC = struct.Struct("<I")
_COMMAND = struct.Struct("<QBBHf")
_MEAS = struct.Struct("<QHHfffff")
_STATE = struct.Struct("<8d")
_STATUS = struct.Struct("<QIHH13I")
_STATUS2 = struct.Struct("<QIHH13IQII")
#: version 2 security fields after the payload: challenge, freshness, key id (then the MAC)
SEC_FIELDS = struct.Struct("<QQI")
MAC_SIZE = 8                     # the MAC truncated to 64 bits [bytes]
HEADER_SIZE = _HEADER.size       # 16
CRC_SIZE = _CRC.size             # 4
SEC_SIZE = SEC_FIELDS.size + MAC_SIZE   # 28
N_STATUS_COUNTERS = 13


# ------------------------------------------------------------------------------- errors
class ProtocolError(ValueError):
    """A frame could not be decoded (one-line message)."""


class CrcError(ProtocolError):
    """The CRC-32 does not match the frame's bytes (corruption on the link)."""


class VersionError(ProtocolError):
    """An intact frame of another protocol version."""


class TruncatedFrameError(ProtocolError):
    """Fewer bytes than the header announces."""


class UnknownFrameTypeError(ProtocolError):
    """An intact frame whose type this version does not define."""


class BadMagicError(ProtocolError):
    """The frame does not start with the sync word 0x5EA7."""


class FrameLengthError(ProtocolError):
    """A payload length that does not fit the frame type (or exceeds MAX_PAYLOAD)."""


class FrameValueError(ProtocolError):
    """A value cannot be packed (out of the field's range)."""


# ------------------------------------------------------------------------------- values
class FrameType(enum.IntEnum):
    """Frame type byte."""

    COMMAND = 1
    MEASUREMENT = 2
    STATUS = 3


class CommandMode(enum.IntEnum):
    """What a command's ``value`` holds."""

    NORMALIZED = 0   # u in [-1, 1], dimensionless (F_a -> k_a u in steady state)
    FORCE_N = 1      # actuator force setpoint [N]


class Flag(enum.IntFlag):
    """Status flags (u16) of measurement and status frames."""

    ACTIVE = 1 << 0             # the actuator applies host commands
    WATCHDOG = 1 << 1           # hardware watchdog tripped: no fresh command, u = 0
    COMMANDED_PASSIVE = 1 << 2  # the host commanded passive (u = 0)
    SATURATED = 1 << 3          # the last command was limited
    RUNNING = 1 << 4            # the device samples and steps
    DRIVE_COMPLETE = 1 << 5     # the emulator reached the end of its scenario
    EMULATED = 1 << 6           # an emulator: measurements carry the plant-state block
    LOST_CONTACT = 1 << 7       # emulator: the wheel left the road in this sample
    HOST_READY = 1 << 8         # host heartbeat: the host is ready, start sampling


class Fault(enum.IntFlag):
    """Fault bits (u16). OVERRUN is a warning; every other bit makes the host report ERROR."""

    OVERRUN = 1 << 0      # device loop overran a tick since the last status
    OVERTRAVEL = 1 << 1   # stroke beyond the configured limit
    OVERTEMP = 1 << 2
    SENSOR = 1 << 3
    SUPPLY = 1 << 4
    DRIVE = 1 << 5        # power stage fault


#: Command flag bit 0: go passive (u = 0), the value is ignored.
CMD_PASSIVE = 1


class Command(NamedTuple):
    """Command payload (host -> device).

    ref_sample : int -- sample counter k of the measurement the command answers;
    mode : CommandMode; value : float -- u [-1] or force setpoint [N];
    flags : int -- :data:`CMD_PASSIVE`.
    """

    ref_sample: int
    mode: int = CommandMode.FORCE_N
    value: float = 0.0
    flags: int = 0


class Measurement(NamedTuple):
    """Measurement payload (device -> host), SI units.

    ``state`` is ``(z1, z1dot, z2, z2dot, z3, z3dot, Fa)`` [m, m/s, N] and ``tyre_dyn_n`` the
    dynamic tyre force [N]: emulator only (None from real hardware).
    """

    sample: int
    flags: int = 0
    faults: int = 0
    seat_accel_m_s2: float = 0.0
    body_accel_m_s2: float = 0.0
    stroke_m: float = 0.0
    actuator_force_n: float = 0.0
    applied_u: float = 0.0
    state: tuple | None = None
    tyre_dyn_n: float | None = None


class Status(NamedTuple):
    """Status payload: device health, or the host's heartbeat. Counters wrap at 2**32."""

    sample: int = 0
    period_ns: int = 0
    flags: int = 0
    faults: int = 0
    watchdog_trips: int = 0
    frames_rx: int = 0
    frames_tx: int = 0
    crc_errors: int = 0
    bad_frames: int = 0
    seq_lost: int = 0
    seq_reordered: int = 0
    cmd_fresh: int = 0
    cmd_held: int = 0
    passive_steps: int = 0
    saturated: int = 0
    overruns: int = 0
    cmd_rejected: int = 0
    ack_freshness: int = 0     # version 2: newest freshness accepted from the peer
    auth_failed: int = 0       # version 2: frames refused, MAC wrong (wrapping u32)
    replayed: int = 0          # version 2: authentic frames refused as not fresh (u32)


Payload = Union[Command, Measurement, Status]


class SecInfo(NamedTuple):
    """The security fields of a version 2 frame, and the bytes its MAC covers."""

    challenge: int
    freshness: int
    key_id: int
    mac: bytes
    signed: bytes


class Frame(NamedTuple):
    """One decoded frame: its type, sequence number, sender timestamp [ns] and payload;
    ``sec`` holds a version 2 frame's security fields (None for version 1)."""

    type: FrameType
    seq: int
    time_ns: int
    payload: Payload
    sec: SecInfo | None = None


_MEAS_SIZES = (_MEAS.size, _MEAS.size + _STATE.size)   # 32, 96
_SIZES = {FrameType.COMMAND: (_COMMAND.size,), FrameType.MEASUREMENT: _MEAS_SIZES,
          FrameType.STATUS: (_STATUS.size,)}
_SIZES2 = {**_SIZES, FrameType.STATUS: (_STATUS2.size,)}


def frame_size(payload_len: int, version: int = VERSION_V1) -> int:
    """Bytes on the wire of a frame with ``payload_len`` payload bytes."""
    sec = SEC_SIZE if version == VERSION_V2 else 0
    return HEADER_SIZE + payload_len + sec + CRC_SIZE


# ------------------------------------------------------------------------------- packing
def _frame(ftype: int, body: bytes, seq: int, time_ns: int, sec=None) -> bytes:
    """Header + body (+ the security fields and MAC that ``sec.seal`` appends to the bytes
    so far: version 2) + CRC-32."""
    if not 0 <= time_ns < 1 << 64:
        raise FrameValueError(f"time_ns must be in [0, 2**64) ns, got {time_ns!r}")
    version = VERSION_V1 if sec is None else VERSION_V2
    head = _HEADER.pack(MAGIC, version, ftype, len(body), seq & 0xFFFF, time_ns)
    data = head + body
    if sec is not None:
        data += sec.seal(data)
    return data + _CRC.pack(zlib.crc32(data))


def pack_command(cmd: Command, seq: int, time_ns: int, sec=None) -> bytes:
    """Frame bytes of a command. ``value`` may be NaN (a device must reject it). With
    ``sec`` (a :class:`~.secure.SecureLink`) a version 2 frame, else version 1."""
    try:
        body = _COMMAND.pack(cmd.ref_sample, int(cmd.mode), cmd.flags, 0, cmd.value)
    except (struct.error, OverflowError) as exc:
        raise FrameValueError(f"command cannot be packed: {exc}") from None
    return _frame(FrameType.COMMAND, body, seq, time_ns, sec)


def pack_measurement(m: Measurement, seq: int, time_ns: int, sec=None) -> bytes:
    """Frame bytes of a measurement; with ``m.state`` the 96-byte emulator layout."""
    emu = int(Flag.EMULATED)
    flags = (int(m.flags) & ~emu) | (emu if m.state is not None else 0)
    try:
        body = _MEAS.pack(m.sample, flags, int(m.faults), m.seat_accel_m_s2, m.body_accel_m_s2,
                          m.stroke_m, m.actuator_force_n, m.applied_u)
        if m.state is not None:
            tyre = m.tyre_dyn_n if m.tyre_dyn_n is not None else math.nan
            body += _STATE.pack(*m.state, tyre)
    except (struct.error, OverflowError, TypeError) as exc:
        raise FrameValueError(f"measurement cannot be packed: {exc}") from None
    return _frame(FrameType.MEASUREMENT, body, seq, time_ns, sec)


def pack_status(s: Status, seq: int, time_ns: int, sec=None) -> bytes:
    """Frame bytes of a status / heartbeat (counters are taken modulo 2**32; version 2
    carries ``ack_freshness``)."""
    counters = [int(v) & 0xFFFFFFFF for v in s[4:17]]
    try:
        head = (s.sample, s.period_ns, int(s.flags), int(s.faults), *counters)
        body = _STATUS.pack(*head) if sec is None else _STATUS2.pack(
            *head, s.ack_freshness, s.auth_failed & 0xFFFFFFFF, s.replayed & 0xFFFFFFFF)
    except (struct.error, OverflowError) as exc:
        raise FrameValueError(f"status cannot be packed: {exc}") from None
    return _frame(FrameType.STATUS, body, seq, time_ns, sec)


def pack(payload: Payload, seq: int, time_ns: int, sec=None) -> bytes:
    """Frame bytes of any payload (dispatch on its class); ``sec``: version 2."""
    if isinstance(payload, Measurement):
        return pack_measurement(payload, seq, time_ns, sec)
    if isinstance(payload, Command):
        return pack_command(payload, seq, time_ns, sec)
    if isinstance(payload, Status):
        return pack_status(payload, seq, time_ns, sec)
    raise TypeError(f"payload must be a Command, Measurement or Status, got "
                    f"{type(payload).__name__}")


# ------------------------------------------------------------------------------- unpacking
def _header(data, offset: int = 0) -> tuple[int, int, int, int, int]:
    """(version, type, length, seq, time_ns) after checking magic and the length bound."""
    magic, version, ftype, length, seq, time_ns = _HEADER.unpack_from(data, offset)
    if magic != MAGIC:
        raise BadMagicError(f"bad magic 0x{magic:04X}, expected 0x{MAGIC:04X}")
    if length > MAX_PAYLOAD:
        raise FrameLengthError(f"payload length {length} exceeds {MAX_PAYLOAD} bytes")
    return version, ftype, length, seq, time_ns


def _body(data, offset: int, version: int, ftype: int, length: int, seq: int,
          time_ns: int, versions: tuple = (VERSION_V1,)) -> Frame:
    end = offset + frame_size(length, version) - CRC_SIZE
    (crc,) = _CRC.unpack_from(data, end)
    calc = zlib.crc32(bytes(data[offset:end]))
    if crc != calc:
        raise CrcError(f"bad CRC 0x{crc:08X}, computed 0x{calc:08X} (seq {seq})")
    if version not in versions:
        raise VersionError(f"protocol version {version}, this host speaks "
                           f"{' or '.join(map(str, versions))}")
    try:
        ftype = FrameType(ftype)
    except ValueError:
        raise UnknownFrameTypeError(f"unknown frame type {ftype}") from None
    sizes = (_SIZES2 if version == VERSION_V2 else _SIZES)[ftype]
    if length not in sizes:
        raise FrameLengthError(f"{ftype.name.lower()} payload of {length} bytes, expected "
                               f"{' or '.join(map(str, sizes))}")
    p = offset + HEADER_SIZE
    sec = None
    if version == VERSION_V2:
        q = p + length
        challenge, fresh, key_id = SEC_FIELDS.unpack_from(data, q)
        q += SEC_FIELDS.size
        sec = SecInfo(challenge, fresh, key_id, bytes(data[q:q + MAC_SIZE]),
                      bytes(data[offset:q]))
    if ftype is FrameType.COMMAND:
        ref, mode, flags, _res, value = _COMMAND.unpack_from(data, p)
        payload: Payload = Command(ref, mode, value, flags)
    elif ftype is FrameType.MEASUREMENT:
        sample, flags, faults, sa, ba, st, fo, ua = _MEAS.unpack_from(data, p)
        has_state = length == _MEAS_SIZES[1]
        if bool(flags & Flag.EMULATED) != has_state:
            raise FrameLengthError(f"measurement of {length} bytes with EMULATED flag "
                                   f"{'set' if flags & Flag.EMULATED else 'clear'}")
        state = tyre = None
        if has_state:
            vals = _STATE.unpack_from(data, p + _MEAS.size)
            state, tyre = vals[:7], vals[7]
        payload = Measurement(sample, flags, faults, sa, ba, st, fo, ua, state, tyre)
    elif version == VERSION_V2:
        payload = Status(*_STATUS2.unpack_from(data, p))
    else:
        payload = Status(*_STATUS.unpack_from(data, p))
    return Frame(ftype, seq, time_ns, payload, sec)


def unpack(data: bytes, versions: tuple = (VERSION_V1,)) -> Frame:
    """Decode exactly one frame (a UDP datagram) of one of ``versions``. A version 2
    frame's MAC is *not* checked here (:meth:`.secure.SecureLink.check` does).

    Raises
    ------
    ProtocolError
        :class:`TruncatedFrameError`, :class:`BadMagicError`, :class:`FrameLengthError`,
        :class:`CrcError`, :class:`VersionError` or :class:`UnknownFrameTypeError`, with a
        one-line message.
    """
    n = len(data)
    if n < HEADER_SIZE:
        raise TruncatedFrameError(f"truncated frame: {n} bytes, a header alone is "
                                  f"{HEADER_SIZE}")
    version, ftype, length, seq, time_ns = _header(data)
    need = frame_size(length, version)
    if n < need:
        raise TruncatedFrameError(f"truncated frame: {n} of {need} bytes")
    if n > need:
        raise FrameLengthError(f"{n - need} trailing bytes after a {need}-byte frame")
    return _body(data, 0, version, ftype, length, seq, time_ns, versions)


@dataclass
class DecodeCounters:
    """Decode statistics of a link (counts since it was opened)."""

    frames: int = 0          # intact frames decoded
    crc_errors: int = 0
    version_errors: int = 0
    bad_frames: int = 0      # bad magic / type / length / truncated datagrams
    garbage_bytes: int = 0   # stream bytes skipped while resynchronising
    last_error: str = ""

    def count(self, exc: ProtocolError) -> None:
        """Count one decode error by its kind and keep its message."""
        if isinstance(exc, CrcError):
            self.crc_errors += 1
        elif isinstance(exc, VersionError):
            self.version_errors += 1
        else:
            self.bad_frames += 1
        self.last_error = str(exc)

    @property
    def errors(self) -> int:
        """All decode errors (CRC, version, malformed)."""
        return self.crc_errors + self.version_errors + self.bad_frames


class FrameDecoder:
    """Frames out of a byte stream (serial line), resynchronising on the magic after garbage
    or a corrupted frame.

    Parameters
    ----------
    counters : DecodeCounters, optional
        Where errors are counted (a new one by default), e.g. a transport's statistics.
    versions : tuple of int, optional
        The protocol versions accepted (default: version 1 only).

    Notes
    -----
    After a bad CRC the decoder skips one byte and searches for the next magic, so a frame
    hidden behind a false sync word is still found. A garbage header can hold the stream
    back by at most ``MAX_PAYLOAD + 48`` bytes (a version 2 frame).
    """

    def __init__(self, counters: DecodeCounters | None = None,
                 versions: tuple = (VERSION_V1,)) -> None:
        self.counters = counters if counters is not None else DecodeCounters()
        self.versions = tuple(versions)
        self._buf = bytearray()

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return the complete intact frames, in order."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        c = self.counters
        while True:
            i = buf.find(MAGIC_BYTES)
            if i < 0:
                keep = 1 if buf[-1:] == MAGIC_BYTES[:1] else 0
                c.garbage_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                return out
            if i:
                c.garbage_bytes += i
                del buf[:i]
            if len(buf) < HEADER_SIZE:
                return out
            try:
                version, ftype, length, seq, time_ns = _header(buf)
            except ProtocolError as exc:
                c.count(exc)
                c.garbage_bytes += 1
                del buf[:1]
                continue
            need = frame_size(length, version)
            if len(buf) < need:
                return out
            try:
                frame = _body(buf, 0, version, ftype, length, seq, time_ns, self.versions)
            except CrcError as exc:
                c.count(exc)
                c.garbage_bytes += 1
                del buf[:1]          # resync: search for the next magic
                continue
            except ProtocolError as exc:
                c.count(exc)         # intact but not for us: skip the whole frame
                del buf[:need]
                continue
            del buf[:need]
            c.frames += 1
            out.append(frame)


# ------------------------------------------------------------------------------- sequence
def seq_diff(a: int, b: int, modulo: int = SEQ_MODULO) -> int:
    """Signed distance ``a - b`` of two sequence numbers, in ``[-modulo/2, modulo/2)``."""
    d = (a - b) % modulo
    return d - modulo if d >= modulo // 2 else d


class SeqEvent(enum.IntEnum):
    """What one received sequence number means."""

    FIRST = 0       # first frame seen
    IN_ORDER = 1    # the next expected number
    GAP = 2         # newer than expected: ``n`` frames are missing (so far)
    LATE = 3        # older than the newest seen and not seen before: reordered
    DUPLICATE = 4   # seen before
    RESYNC = 5      # a jump larger than max_gap: the sender restarted; new baseline


class SequenceTracker:
    """Drop, reorder and duplicate detection on 16-bit wrapping sequence numbers.

    Parameters
    ----------
    history : int, optional
        How many of the most recent numbers are remembered to tell a late frame from a
        duplicate (default 64).
    max_gap : int, optional
        A forward jump of more than this many frames is taken as a sender restart
        (:attr:`SeqEvent.RESYNC`), not as that many losses (default 1000).

    Notes
    -----
    ``lost`` counts frames that never arrived (a frame lost to a bad CRC included); a late
    frame that fills a gap decrements it again and counts as ``reordered``, as RTP counts.
    """

    def __init__(self, history: int = 64, max_gap: int = 1000) -> None:
        self.history = int(history)
        self.max_gap = int(max_gap)
        self.reset()

    def reset(self) -> None:
        self.highest: int | None = None
        self._mask = 0           # bit i set: highest - i received
        self.received = 0
        self.lost = 0
        self.reordered = 0
        self.duplicates = 0
        self.resyncs = 0

    def update(self, seq: int) -> tuple[SeqEvent, int]:
        """Record ``seq``; return ``(event, n)`` (n = frames missing for GAP, else 0).

        The frame is new (worth processing) for FIRST, IN_ORDER, GAP and RESYNC.
        """
        seq &= 0xFFFF
        self.received += 1
        if self.highest is None:
            self.highest, self._mask = seq, 1
            return SeqEvent.FIRST, 0
        ahead = seq_diff(seq, self.highest)
        if 1 <= ahead <= self.max_gap + 1:
            self.highest = seq
            self._mask = ((self._mask << ahead) | 1) & ((1 << self.history) - 1)
            if ahead == 1:
                return SeqEvent.IN_ORDER, 0
            self.lost += ahead - 1
            return SeqEvent.GAP, ahead - 1
        back = -ahead
        if 0 <= back < self.history:
            bit = 1 << back
            if self._mask & bit:
                self.duplicates += 1
                return SeqEvent.DUPLICATE, 0
            self._mask |= bit
            self.lost = max(0, self.lost - 1)
            self.reordered += 1
            return SeqEvent.LATE, 0
        if 0 < back <= SEQ_MODULO // 2 and back <= self.max_gap:
            self.reordered += 1      # too late to tell from a duplicate
            return SeqEvent.LATE, 0
        self.resyncs += 1
        self.highest, self._mask = seq, 1
        return SeqEvent.RESYNC, 0

"""Vectorised extraction of fields from CDR-serialised ROS 2 messages, with numpy.

A ROS 2 message is serialised as XCDR1 (``ros2`` plain CDR): a 4-byte encapsulation header
(``00 01`` little-endian, ``00 00`` big-endian), then the fields, each aligned to its own size
relative to the end of that header. Strings (``header.frame_id``, ``JointState.name``) and
sequences make the offsets of the later fields variable, so a single fixed layout does not fit
every message. Here a message is *walked* once in pure Python (:class:`Walker`) to find the byte
offset of every wanted field and the bytes that decide the layout (string and sequence lengths,
string contents, the encapsulation kind). Every other message of the batch with the same length
and the same layout bytes has its fields at the same offsets, so they are gathered for all of
them at once with numpy. The rest of the batch is walked again (a new layout); a batch with
more than :data:`MAX_LAYOUTS` layouts is finished message by message with the walker itself.

Supported types (the 1 kHz topics of the graph, and the comfort metrics):
``sensor_msgs/msg/Imu``, ``sensor_msgs/msg/JointState``, ``geometry_msgs/msg/Vector3Stamped``,
``geometry_msgs/msg/WrenchStamped``, ``std_msgs/msg/Float64``. Tested against
``rclpy.serialization.deserialize_message`` (``tests/test_analyze.py``).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

__all__ = ["read_diagnostic_array", "read_vector3_stamped", "FAST_TYPES", "MAX_LAYOUTS", "CdrError", "Layout", "Walker", "RoadChunkReader",
           "JointStateView", "JointStateReader", "decode_batch", "walk", "read_at"]

#: Layouts per batch tried vectorised before finishing the batch message by message.
MAX_LAYOUTS = 32


class CdrError(ValueError):
    """A message's bytes do not hold the type it is recorded as (truncated or corrupt)."""


@dataclass
class Layout:
    """Where the wanted fields of one message layout are.

    Attributes
    ----------
    size : int
        Total message length in bytes (encapsulation header included).
    fields : dict of str to (int, str)
        Field name -> (byte offset from the start of the message, numpy dtype string).
    key_offsets : (k,) int ndarray
        Offsets of the bytes that decide the layout (lengths, string contents, header kind).
    key_bytes : (k,) uint8 ndarray
        Their values in the message the layout was found in.
    frame_id : str
        ``header.frame_id`` of that message ('' for types without a header).
    usable : bool
        False when the message lacks a wanted field (e.g. a JointState with fewer than three
        joints): messages of that layout are counted, not decoded.
    """

    size: int
    fields: dict[str, tuple[int, str]]
    key_offsets: np.ndarray
    key_bytes: np.ndarray
    frame_id: str = ""
    usable: bool = True

    def key_words(self) -> list[tuple[int, str, int]]:
        """The key bytes as few wide words: ``(offset, "<u8" | "<u4" | "<u2" | "u1", value)``.

        Contiguous runs of key bytes are cut into 8-, 4-, 2- and 1-byte pieces, so checking
        that a message has this layout costs a handful of vectorised reads.
        """
        offs = self.key_offsets.tolist()
        val = dict(zip(offs, self.key_bytes.tolist()))
        words = []
        i = 0
        while i < len(offs):
            j = i
            while j + 1 < len(offs) and offs[j + 1] == offs[j] + 1:
                j += 1
            o, left = offs[i], j - i + 1
            while left:
                w = 8 if left >= 8 else 4 if left >= 4 else 2 if left >= 2 else 1
                v = int.from_bytes(bytes(val[o + k] for k in range(w)), "little")
                words.append((o, "u1" if w == 1 else f"<u{w}", v))
                o += w
                left -= w
            i = j + 1
        return words


@dataclass
class Walker:
    """A cursor over one CDR message that records field offsets and layout-deciding bytes."""

    data: bytes
    pos: int = 4
    fields: dict = field(default_factory=dict)
    keys: list = field(default_factory=list)
    #: offsets of the alignment padding passed over (its bytes are unspecified in CDR)
    padding: list = field(default_factory=list)

    def __post_init__(self) -> None:
        if len(self.data) < 4:
            raise CdrError(f"{len(self.data)} bytes is shorter than the CDR header")
        kind = self.data[1]
        if self.data[0] != 0 or kind not in (0, 1):
            raise CdrError(f"encapsulation {self.data[:2].hex()} is not plain CDR (0000/0001)")
        self.end = "<" if kind == 1 else ">"
        self.keys.extend((0, 1))

    def _align(self, n: int) -> None:
        rel = self.pos - 4
        start, self.pos = self.pos, 4 + (rel + n - 1) // n * n
        if self.pos > start:
            self.padding.extend(range(start, self.pos))

    def _need(self, n: int) -> None:
        if self.pos + n > len(self.data):
            raise CdrError(f"message ends at byte {len(self.data)}, field needs "
                           f"{self.pos + n}")

    def scalar(self, name: str | None, code: str, size: int) -> None:
        """A fixed-size field of numpy kind ``code`` (``f``, ``i``, ``u``) and ``size`` bytes."""
        self._align(size)
        self._need(size)
        if name is not None:
            self.fields[name] = (self.pos, f"{self.end}{code}{size}")
        self.pos += size

    def skip(self, size: int, count: int) -> None:
        """``count`` fixed-size elements of ``size`` bytes that are not wanted."""
        if count:
            self._align(size)
            self._need(size * count)
            self.pos += size * count

    def length(self) -> int:
        """A uint32 string or sequence length; its bytes decide the layout."""
        self._align(4)
        self._need(4)
        (n,) = struct.unpack_from(self.end + "I", self.data, self.pos)
        self.keys.extend(range(self.pos, self.pos + 4))
        self.pos += 4
        return n

    def string(self) -> str:
        """A string: its length and its characters decide the layout."""
        n = self.length()
        self._need(n)
        raw = self.data[self.pos:self.pos + n]
        self.keys.extend(range(self.pos, self.pos + n))
        self.pos += n
        return raw.rstrip(b"\0").decode("utf-8", "replace")

    def header(self) -> str:
        self.scalar("stamp_sec", "i", 4)
        self.scalar("stamp_nanosec", "u", 4)
        return self.string()

    def f8_sequence(self, name: str, keep: int) -> int:
        """A float64 sequence; the first ``keep`` elements are fields ``name0 .. name{keep-1}``."""
        n = self.length()
        if n:
            self._align(8)
            self._need(8 * n)
            for i in range(min(n, keep)):
                self.fields[f"{name}{i}"] = (self.pos + 8 * i, self.end + "f8")
            self.pos += 8 * n
        return n

    def layout(self, frame_id: str = "", usable: bool = True) -> Layout:
        offs = np.unique(np.array(self.keys, dtype=np.int64))
        raw = np.frombuffer(self.data, dtype=np.uint8)
        return Layout(len(self.data), dict(self.fields), offs, raw[offs].copy(), frame_id,
                      usable)


def _imu(w: Walker) -> Layout:
    frame = w.header()
    w.skip(8, 4 + 9)                  # orientation, orientation_covariance
    w.skip(8, 3 + 9)                  # angular_velocity, angular_velocity_covariance
    w.skip(8, 2)                      # linear_acceleration.x, .y
    w.scalar("az", "f", 8)
    w.skip(8, 9)                      # linear_acceleration_covariance
    return w.layout(frame)


def _joint_state(w: Walker) -> Layout:
    frame = w.header()
    n_names = w.length()
    for _ in range(n_names):
        w.string()
    n = [w.f8_sequence(s, 3) for s in ("position", "velocity", "effort")]
    return w.layout(frame, usable=min(n) >= 3)


def _vector3_stamped(w: Walker) -> Layout:
    frame = w.header()
    w.scalar("x", "f", 8)
    w.scalar("y", "f", 8)
    w.scalar("z", "f", 8)
    return w.layout(frame)


def _wrench_stamped(w: Walker) -> Layout:
    frame = w.header()
    w.skip(8, 2)                      # force.x, .y
    w.scalar("fz", "f", 8)
    w.skip(8, 3)                      # torque
    return w.layout(frame)


def _float64(w: Walker) -> Layout:
    w.scalar("data", "f", 8)
    return w.layout()


#: ``pkg/msg/Type`` -> walker of one message.
FAST_TYPES = {
    "sensor_msgs/msg/Imu": _imu,
    "sensor_msgs/msg/JointState": _joint_state,
    "geometry_msgs/msg/Vector3Stamped": _vector3_stamped,
    "geometry_msgs/msg/WrenchStamped": _wrench_stamped,
    "std_msgs/msg/Float64": _float64,
}


def walk(type_name: str, data: bytes) -> Layout:
    """The layout of one message (its fields' offsets), walking it in pure Python.

    Raises
    ------
    CdrError
        If the bytes are too short for the type or not plain CDR.
    """
    return FAST_TYPES[type_name](Walker(bytes(data)))


def read_at(buf: np.ndarray, pos: np.ndarray, dtype: str) -> np.ndarray:
    """Values of ``dtype`` (e.g. ``"<f8"``) stored at any byte offsets ``pos`` of ``buf``.

    ``buf`` (uint8, contiguous) is viewed as overlapping items of ``dtype`` starting at every
    byte (stride 1), so one fancy index gathers them all, whatever their alignment.
    """
    dt = np.dtype(dtype)
    view = np.ndarray(shape=(max(buf.size - dt.itemsize + 1, 0),), dtype=dt, buffer=buf,
                      strides=(1,))
    return view[pos]


def decode_batch(type_name: str, buf: np.ndarray, starts: np.ndarray,
                 sizes: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, list[str]]:
    """Decode the wanted fields of many messages of one type stored in one byte buffer.

    Parameters
    ----------
    type_name : str
        One of :data:`FAST_TYPES`.
    buf : (N,) uint8 ndarray
        Bytes holding the messages.
    starts, sizes : (n,) int64 ndarray
        Offset in ``buf`` and length [bytes] of each message.

    Returns
    -------
    columns : dict of str to (n,) ndarray
        Field name -> values, float64 or int64 (NaN / 0 where ``ok`` is False).
    ok : (n,) bool ndarray
        Messages whose layout holds every wanted field.
    frames : list of str
        The distinct ``header.frame_id`` values met.

    Raises
    ------
    CdrError
        If a message is too short for its type or is not plain CDR.
    """
    n = int(starts.size)
    cols: dict[str, np.ndarray] = {}
    ok = np.zeros(n, dtype=bool)
    frames: list[str] = []
    remaining = np.arange(n)
    layouts = 0

    def put(name: str, idx: np.ndarray, values: np.ndarray) -> None:
        col = cols.get(name)
        if col is None:
            if idx.size == n:            # one layout for the whole batch: no scatter
                cols[name] = values
                return
            col = cols[name] = np.full(n, np.nan) if values.dtype.kind == "f" else \
                np.zeros(n, dtype=np.int64)
        col[idx] = values

    while remaining.size:
        first = int(remaining[0])
        s0 = int(starts[first])
        lay = walk(type_name, buf[s0:s0 + int(sizes[first])].tobytes())
        if lay.frame_id not in frames:
            frames.append(lay.frame_id)
        layouts += 1
        if layouts > MAX_LAYOUTS:        # too varied for vectorising: one by one
            for i in remaining.tolist():
                s = int(starts[i])
                lay = walk(type_name, buf[s:s + int(sizes[i])].tobytes())
                if lay.frame_id not in frames:
                    frames.append(lay.frame_id)
                if not lay.usable:
                    continue
                raw = buf[s:s + lay.size].tobytes()
                ok[i] = True
                for name, (off, dt) in lay.fields.items():
                    put(name, np.array([i]), np.frombuffer(raw, dt, 1, off).astype(
                        np.float64 if dt[1] == "f" else np.int64))
            break
        same = sizes[remaining] == lay.size
        cand = remaining if same.all() else remaining[same]
        for off, dt, value in lay.key_words():
            if cand.size == 0:
                break
            match = read_at(buf, starts[cand] + off, dt) == value
            if not match.all():
                cand = cand[match]
        if lay.usable:
            ok[cand] = True
            st = starts[cand]
            for name, (off, dt) in lay.fields.items():
                v = read_at(buf, st + off, dt)
                put(name, cand, v.astype(np.float64 if dt[1] == "f" else np.int64, copy=False))
        if cand.size == remaining.size:
            break
        mask = np.ones(remaining.size, dtype=bool)
        mask[np.searchsorted(remaining, cand)] = False
        remaining = remaining[mask]
    return cols, ok, frames


class RoadChunkReader:
    """Read /road/profile chunks (``trajectory_msgs/JointTrajectory``) from their CDR bytes,
    without building message objects: the plant's road subscription takes raw bytes.

    A chunk is walked once per layout (its length and the bytes of every string and
    sequence length); the offsets of each point's ``positions[0]`` and ``time_from_start``
    are kept, and every later chunk with the same size and layout bytes is read with three
    numpy gathers. The road node sends one layout per chunk length, so in a drive this walks
    once or twice. ``tests/test_cdr_template.py`` checks it against rclpy's deserialiser.
    """

    def __init__(self, max_layouts: int = 8) -> None:
        self._layouts: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                            np.ndarray, str]]] = {}
        self._max = max_layouts

    def read(self, data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t_ns, z_m, has_z)`` of one chunk's points: ``time_from_start`` [ns] (int64),
        ``positions[0]`` [m] (NaN where a point has no position) and which points have one.

        Raises
        ------
        CdrError
            If the bytes are not a plain-CDR JointTrajectory.
        """
        buf = np.frombuffer(data, dtype=np.uint8)
        for keys, key_bytes, zpos, tpos, has_z, end in self._layouts.get(len(data), ()):
            if np.array_equal(buf[keys], key_bytes):
                return self._gather(buf, zpos, tpos, has_z, end)
        lay = self._walk(bytes(data))
        cached = self._layouts.setdefault(len(data), [])
        if len(cached) < self._max:
            cached.append(lay)
        return self._gather(buf, *lay[2:])

    @staticmethod
    def _gather(buf, zpos, tpos, has_z, end):
        z = np.full(has_z.size, np.nan)
        z[has_z] = read_at(buf, zpos, end + "f8")
        t = read_at(buf, tpos, end + "i4").astype(np.int64) * 1_000_000_000 + read_at(
            buf, tpos + 4, end + "u4").astype(np.int64)
        return t, z, has_z

    @staticmethod
    def _walk(data: bytes):
        w = Walker(data)
        w.header()
        for _ in range(w.length()):              # joint_names
            w.string()
        zpos, tpos, has_z = [], [], []
        for _ in range(w.length()):              # points
            n = w.length()                       # positions
            if n:
                w._align(8)
                w._need(8 * n)
                zpos.append(w.pos)
                w.pos += 8 * n
            has_z.append(n > 0)
            for _seq in range(3):                # velocities, accelerations, effort
                w.skip(8, w.length())
            w._align(4)
            w._need(8)
            tpos.append(w.pos)
            w.pos += 8
        keys = np.unique(np.array(w.keys, dtype=np.int64))
        raw = np.frombuffer(data, dtype=np.uint8)
        return (keys, raw[keys].copy(), np.array(zpos, dtype=np.int64),
                np.array(tpos, dtype=np.int64), np.array(has_z, dtype=bool), w.end)


_V3S = {e: (struct.Struct(e + "iII"), struct.Struct(e + "ddd")) for e in "<>"}


def read_vector3_stamped(data: bytes) -> tuple[int, int, str, float, float, float]:
    """One ``geometry_msgs/Vector3Stamped`` from its CDR bytes, without a message object:
    ``(stamp sec, stamp nanosec, frame_id, x, y, z)`` (the plant's command: u = z).

    Raises
    ------
    CdrError
        If the bytes are not a plain-CDR Vector3Stamped (truncated, wrong encapsulation).
    """
    n = len(data)
    if n < 16 or data[0] != 0 or data[1] not in (0, 1):
        raise CdrError(f"{n} bytes are not a plain-CDR Vector3Stamped")
    head, vec = _V3S["<" if data[1] == 1 else ">"]
    sec, nsec, slen = head.unpack_from(data, 4)
    pos = 4 + 12 + slen                 # the string ends here; its NUL is inside slen
    pos = 4 + (pos - 4 + 7) // 8 * 8    # the doubles align to 8 from the header's end
    if slen < 1 or pos + 24 > n:
        raise CdrError(f"{n} bytes are too short for a Vector3Stamped (frame_id {slen} B)")
    x, y, z = vec.unpack_from(data, pos)
    frame = data[16:16 + slen - 1].decode("utf-8", "replace")
    return sec, nsec, frame, x, y, z


def read_diagnostic_array(data: bytes) -> list[dict]:
    """The statuses of one ``diagnostic_msgs/DiagnosticArray`` from its CDR bytes: a list of
    ``{"name", "level" (int), "message", "hardware_id", "values" {key: value}}``, as the
    analysis keeps them (no rclpy).

    Raises
    ------
    CdrError
        If the bytes are not a plain-CDR DiagnosticArray.
    """
    w = Walker(bytes(data))
    w.header()
    out = []
    for _ in range(w.length()):                  # status
        w._need(1)
        level = w.data[w.pos]
        w.pos += 1
        name, message, hardware_id = w.string(), w.string(), w.string()
        values = {}
        for _kv in range(w.length()):
            key = w.string()
            values[key] = w.string()
        out.append({"name": name, "level": int(level), "message": message,
                    "hardware_id": hardware_id, "values": values})
    return out


class JointStateView(NamedTuple):
    """The fields of one ``sensor_msgs/JointState`` that the controller reads: stamp (sec,
    nanosec), frame_id, and the position [m], velocity [m/s] and effort [N] tuples."""

    sec: int
    nanosec: int
    frame_id: str
    position: tuple
    velocity: tuple
    effort: tuple


class JointStateReader:
    """``JointState`` CDR bytes -> :class:`JointStateView`, for a 1 kHz subscriber that takes
    raw bytes: rclpy's deserialisation into a message object (three array.array sequences,
    a list of name strings) cost the controller's loop ~0.1 ms per state on the bench box.

    Each layout (size, frame_id, joint names, sequence lengths) is walked once; a later
    message of the same size is checked against the layout's bytes (a few slice compares)
    and read with ``struct.unpack_from``. Any valid JointState is read, whatever its
    lengths; ``tests/test_cdr_template.py`` checks it against rclpy's deserialiser.
    """

    def __init__(self, max_layouts: int = 8) -> None:
        self._layouts: dict[int, list] = {}
        self._max = max_layouts

    def read(self, data: bytes) -> JointStateView:
        """Raises :class:`CdrError` if ``data`` is not a plain-CDR JointState."""
        for segs, frame, end, seqs in self._layouts.get(len(data), ()):
            if all(data[a:b] == v for a, b, v in segs):
                break
        else:
            segs, frame, end, seqs = lay = self._walk(bytes(data))
            cached = self._layouts.setdefault(len(data), [])
            if len(cached) < self._max:
                cached.append(lay)
        sec, nsec = struct.unpack_from(end + "iI", data, 4)
        p, v, e = (st.unpack_from(data, at) for st, at in seqs)
        return JointStateView(sec, nsec, frame, p, v, e)

    @staticmethod
    def _walk(data: bytes):
        w = Walker(data)
        frame = w.header()
        for _ in range(w.length()):              # name
            w.string()
        seqs = []
        for _ in range(3):                       # position, velocity, effort
            n = w.length()
            if n:
                w._align(8)
                w._need(8 * n)
            seqs.append((struct.Struct(f"{w.end}{n}d"), w.pos))
            w.pos += 8 * n
        offs = sorted(set(w.keys))
        segs, i = [], 0
        while i < len(offs):                     # contiguous runs of layout bytes
            j = i
            while j + 1 < len(offs) and offs[j + 1] == offs[j] + 1:
                j += 1
            segs.append((offs[i], offs[j] + 1, data[offs[i]:offs[j] + 1]))
            i = j + 1
        return segs, frame, w.end, seqs

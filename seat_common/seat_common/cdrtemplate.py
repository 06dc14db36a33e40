"""Pre-serialised CDR for the 1 kHz publishers: rclpy serialises a message once, the loop
writes only the fields that change into a copy of those bytes and publishes the bytes.

rclpy's ``Publisher.publish(msg)`` converts the Python message to C field by field (every
sequence element is checked) before Fast DDS sees it; for the plant's five messages per step
that conversion cost about as much as the middleware itself. ``Publisher.publish(bytes)``
(rmw ``publish_serialized_message``) skips it. The byte layout is never computed here: it is
what ``rclpy.serialization.serialize_message`` writes, with every varying field set to a
distinct sentinel and each sentinel then located in the bytes. A message whose varying
fields are fixed-size (stamps, float64 scalars, elements of sequences whose length does not
change) keeps that layout for every value, which ``tests/test_cdr_template.py`` checks
against rclpy's deserialiser.
"""
from __future__ import annotations

import struct
from typing import Sequence

__all__ = ["CdrTemplate", "find_unique"]

_STAMP = struct.Struct("<iI")
_SEC_MARK, _NSEC_MARK = 0x7A5A3C1E, 0x3B1D2E4F   # sentinel stamp (nanosec < 1e9)


def find_unique(raw: bytes, pattern: bytes, what: str) -> int:
    """Offset of the only occurrence of ``pattern`` in ``raw``; RuntimeError naming ``what``
    if it occurs zero or several times (the layout is then not the one expected)."""
    at = raw.find(pattern)
    if at < 0 or raw.count(pattern) != 1:
        raise RuntimeError(f"CDR layout of {what} is not the one expected: its sentinel "
                           f"occurs {raw.count(pattern)} times")
    return at


def _sentinel(i: int) -> float:
    """A float64 whose 8 bytes occur nowhere else in a small message."""
    return -1.2345678901234567e-300 * (i + 3)


def _set(msg, path: str, value: float) -> None:
    """``msg.a.b[i] = value`` for ``path`` ``"a.b[i]"`` (sequence elements included)."""
    *parents, last = path.split(".")
    obj = msg
    for p in parents:
        obj = getattr(obj, p)
    if last.endswith("]"):
        name, idx = last[:-1].split("[")
        seq = list(getattr(obj, name))
        seq[int(idx)] = value
        setattr(obj, name, seq)
    else:
        setattr(obj, last, value)


class CdrTemplate:
    """One message type's CDR with a ``header.stamp`` and some float64 fields to fill.

    Parameters
    ----------
    msg : ROS 2 message
        Everything that does not change per sample already set (frame_id, joint names,
        covariances, sequence lengths). It is not modified.
    fields : sequence of str
        Paths of the float64 fields that change, e.g. ``"linear_acceleration.z"`` or
        ``"position[2]"``; :meth:`encode` takes their values in this order.
    """

    def __init__(self, msg, fields: Sequence[str]) -> None:
        from rclpy.serialization import deserialize_message, serialize_message
        self.msg_type = type(msg)
        self.fields = tuple(fields)
        probe = deserialize_message(serialize_message(msg), self.msg_type)
        probe.header.stamp.sec, probe.header.stamp.nanosec = _SEC_MARK, _NSEC_MARK
        for i, f in enumerate(self.fields):
            _set(probe, f, _sentinel(i))
        raw = serialize_message(probe)
        name = self.msg_type.__name__
        self._stamp_at = find_unique(raw, _STAMP.pack(_SEC_MARK, _NSEC_MARK), name)
        offsets = [find_unique(raw, struct.pack("<d", _sentinel(i)), f"{name}.{f}")
                   for i, f in enumerate(self.fields)]
        # contiguous fields (a sequence's elements) are written by one pack_into
        self._runs: list[tuple[struct.Struct, int, int, int]] = []   # (packer, at, i0, n)
        i = 0
        while i < len(offsets):
            n = 1
            while i + n < len(offsets) and offsets[i + n] == offsets[i] + 8 * n:
                n += 1
            self._runs.append((struct.Struct(f"<{n}d"), offsets[i], i, n))
            i += n
        self._buf = bytearray(raw)

    def encode(self, sec: int, nanosec: int, *values: float) -> bytes:
        """The message's CDR with ``header.stamp = (sec, nanosec)`` and the fields set to
        ``values`` (in the order of ``fields``), ready for ``Publisher.publish``."""
        buf = self._buf
        _STAMP.pack_into(buf, self._stamp_at, sec, nanosec)
        for packer, at, i0, n in self._runs:
            packer.pack_into(buf, at, *values[i0:i0 + n])
        return bytes(buf)

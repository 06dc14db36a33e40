"""Read the messages of chosen topics from a rosbag2 MCAP bag into numpy columns, fast.

The generic path (``BagReader`` + ``rclpy.serialization.deserialize_message``) costs several
microseconds per message in Python. Here the MCAP indexes do the work: each file's summary
(checked by :func:`seat_common.bag._files.read_summary`) lists its chunks, each chunk's message
index records give the offset of every message of a channel inside the chunk, so a batch of
chunks is read in one system call, decompressed if needed, its CRC checked, and the message
records of the wanted channels are located and checked (opcode, channel id, bounds) with numpy
gathers; their CDR payloads are then decoded with :func:`seat_common.cdr.decode_batch`.
Types without a fast decoder (``/diagnostics`` and the like, a few messages per second) are
returned as their CDR bytes. Files without chunk indexes, or chunks without message indexes,
are read with a plain record scan. Messages come out in log-time order (stable), as
``BagReader`` yields them.
"""
from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seat_common.bag._files import bag_files, read_summary, recorder_was_killed, recover_hint
from seat_common.errors import BagError
from seat_common.cdr import FAST_TYPES, CdrError, decode_batch, read_at

__all__ = ["TopicData", "read_topics", "BATCH_BYTES"]

#: Bytes of file read (and decoded) at once, and of decompressed chunk data held at once;
#: bounds the memory a big bag needs whatever its length or compression.
BATCH_BYTES = 48 * 1024 * 1024
_OP_CHUNK, _OP_MESSAGE, _OP_MESSAGE_INDEX = 0x06, 0x05, 0x07
_MSG_HEAD = 1 + 8 + 2 + 4 + 8 + 8            # opcode, length, channel, sequence, two times


@dataclass
class TopicData:
    """The messages of one topic, in log-time order.

    Attributes
    ----------
    topic, type_name : str
    log_ns, publish_ns : (n,) int64 ndarray
        Receive and send times, integer ns since the epoch.
    columns : dict of str to (n,) ndarray
        Decoded fields (fast types only; see :mod:`.cdr`), NaN / 0 where ``ok`` is False.
    ok : (n,) bool ndarray
        Messages holding every wanted field (fast types only).
    frames : list of str
        Distinct ``header.frame_id`` values (fast types only).
    raw : list of bytes
        CDR payloads (types without a fast decoder only).
    """

    topic: str
    type_name: str
    log_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    publish_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    columns: dict = field(default_factory=dict)
    ok: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    frames: list = field(default_factory=list)
    raw: list = field(default_factory=list)

    @property
    def count(self) -> int:
        return int(self.log_ns.size)


class _Parts:
    """Per-topic pieces collected over batches, concatenated at the end."""

    def __init__(self, topic: str, type_name: str) -> None:
        self.topic, self.type_name = topic, type_name
        self.fast = type_name in FAST_TYPES
        self.log: list[np.ndarray] = []
        self.pub: list[np.ndarray] = []
        self.cols: list[dict] = []
        self.ok: list[np.ndarray] = []
        self.frames: list[str] = []
        self.raw: list[bytes] = []

    def stage(self, buf: np.ndarray, rec: np.ndarray, length: np.ndarray, bag_dir: Path,
              where: str) -> tuple:
        """Decode the message records at offsets ``rec`` of ``buf`` (already checked)."""
        log = _u64(buf, rec + 15)
        pub = _u64(buf, rec + 23)
        starts = rec + _MSG_HEAD
        sizes = length - (_MSG_HEAD - 9)
        if not self.fast:
            return (log, pub, [buf[s:s + n].tobytes()
                               for s, n in zip(starts.tolist(), sizes.tolist())])
        try:
            return (log, pub, decode_batch(self.type_name, buf, starts, sizes))
        except CdrError as exc:
            raise BagError(f"{where}: a {self.type_name} message on {self.topic} is "
                           f"corrupt ({exc}); {recover_hint(bag_dir)}") from None

    def commit(self, staged: tuple) -> None:
        log, pub, decoded = staged
        self.log.append(log)
        self.pub.append(pub)
        if not self.fast:
            self.raw += decoded
            return
        cols, ok, frames = decoded
        self.cols.append(cols)
        self.ok.append(ok)
        self.frames += [f for f in frames if f not in self.frames]

    def finish(self) -> TopicData:
        d = TopicData(self.topic, self.type_name, frames=self.frames)
        if not self.log:
            return d
        log = np.concatenate(self.log).astype(np.int64)
        sorted_ = bool(np.all(log[1:] >= log[:-1]))
        order = None if sorted_ else np.argsort(log, kind="stable")
        d.log_ns = log if sorted_ else log[order]
        pub = np.concatenate(self.pub).astype(np.int64)
        d.publish_ns = pub if sorted_ else pub[order]
        if self.fast:
            dtypes = {k: v.dtype for c in self.cols for k, v in c.items()}
            lens = [o.size for o in self.ok]
            for k, dt in dtypes.items():
                fill = np.nan if dt.kind == "f" else 0
                parts = [c.get(k, np.full(n, fill, dtype=dt)) for c, n in zip(self.cols, lens)]
                col = np.concatenate(parts)
                d.columns[k] = col if sorted_ else col[order]
            ok = np.concatenate(self.ok)
            d.ok = ok if sorted_ else ok[order]
        else:
            d.raw = self.raw if sorted_ else [self.raw[i] for i in order.tolist()]
        return d


def _u64(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    return read_at(buf, at, "<u8").view(np.int64)


def _u16(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    return read_at(buf, at, "<u2")


_POOL = None


def _crc_pool():
    """A thread for the chunk CRCs (zlib releases the GIL), overlapping the decoding."""
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor
        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="seatstack-crc")
    return _POOL


def _first_bad_crc(items: list) -> str | None:
    """``where`` of the first ``(data, crc, where)`` whose CRC-32 does not match, or None."""
    for data, crc, where in items:
        if zlib.crc32(data) != crc:
            return where
    return None


def _scan_records(buf: np.ndarray, start: int, end: int, where: str,
                  bag_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Offsets and channel ids of the Message records in ``buf[start:end]`` (linear scan)."""
    raw = buf[start:end].tobytes()
    offs, chans = [], []
    p = 0
    n = len(raw)
    while p < n:
        if p + 9 > n:
            raise BagError(f"{where}: record at byte {p} is cut off; {recover_hint(bag_dir)}")
        op = raw[p]
        (ln,) = struct.unpack_from("<Q", raw, p + 1)
        if p + 9 + ln > n:
            raise BagError(f"{where}: record at byte {p} runs past the end; "
                           f"{recover_hint(bag_dir)}")
        if op == _OP_MESSAGE:
            offs.append(start + p)
            chans.append(struct.unpack_from("<H", raw, p + 9)[0])
        p += 9 + ln
    return np.array(offs, dtype=np.int64), np.array(chans, dtype=np.int64)


class _FileScan:
    def __init__(self, path: Path, bag_dir: Path, topics: Mapping[str, str],
                 parts: dict[str, _Parts], validate_crc: bool,
                 progress: Callable[[int], None] | None) -> None:
        self.path, self.bag_dir, self.parts = path, bag_dir, parts
        self.validate_crc = validate_crc
        self.progress = progress
        summary = read_summary(path, bag_dir)
        self.summary = summary
        self.wanted = {cid: ch.topic for cid, ch in summary.channels.items()
                       if ch.topic in topics}
        for cid, ch in summary.channels.items():
            if cid in self.wanted and ch.message_encoding != "cdr":
                raise BagError(f"{path}: topic {ch.topic} is encoded {ch.message_encoding!r}, "
                               "not 'cdr'; only ROS 2 (CDR) bags can be analysed")

    def bytes_total(self) -> int:
        return sum(c.chunk_length + c.message_index_length
                   for c in self.summary.chunk_indexes) or self.path.stat().st_size

    def run(self) -> None:
        """Read every wanted message of the file; any malformed structure is a BagError."""
        try:
            self._run()
        except BagError:
            raise
        except (struct.error, ValueError, IndexError, OverflowError) as exc:
            raise BagError(f"{self.path} is corrupt ({type(exc).__name__}: {exc}); "
                           f"{recover_hint(self.bag_dir)}") from None

    def _run(self) -> None:
        chunks = sorted(self.summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        stats = self.summary.statistics
        if not chunks:
            if stats is not None and stats.message_count:
                self._unchunked()
            if self.progress:
                self.progress(self.path.stat().st_size)
            return
        batch: list = []
        span = unpacked = 0
        for c in chunks:            # every chunk, even without a wanted topic: its CRC too
            batch.append(c)
            span = c.chunk_start_offset + c.chunk_length + c.message_index_length - \
                batch[0].chunk_start_offset
            # a compressed batch is held decompressed too: bound that, not only the file span
            unpacked += c.uncompressed_size if c.compression else 0
            if max(span, unpacked) >= BATCH_BYTES:
                self._batch(batch)
                batch = []
                unpacked = 0
        if batch:
            self._batch(batch)

    def _where(self, c) -> str:
        return f"{self.path} (chunk at byte {c.chunk_start_offset})"

    def _batch(self, chunks: list) -> None:
        base = chunks[0].chunk_start_offset
        last = chunks[-1]
        size = last.chunk_start_offset + last.chunk_length + last.message_index_length - base
        fbuf = np.empty(size, dtype=np.uint8)
        mv = memoryview(fbuf)
        with open(self.path, "rb") as fh:
            fh.seek(base)
            got = fh.readinto(mv)
        if got != size:
            raise BagError(f"{self.path} is shorter than its chunk index says; "
                           f"{recover_hint(self.bag_dir)}")
        raw = fbuf
        pieces: list[np.ndarray] = []       # decompressed chunks (compressed files only)
        # channel -> [(0: file buffer | 1: decompressed buffer, offsets, end of records)]
        found: dict[int, list[tuple[int, np.ndarray, int]]] = {}
        crcs = []
        shift = 0
        for c in chunks:
            where = self._where(c)
            o = c.chunk_start_offset - base
            if fbuf[o] != _OP_CHUNK:
                raise BagError(f"{where} is not a chunk record; {recover_hint(self.bag_dir)}")
            crc, clen = struct.unpack_from("<II", raw, o + 33)
            comp = mv[o + 41:o + 41 + clen].tobytes().decode("ascii", "replace")
            (rlen,) = struct.unpack_from("<Q", raw, o + 41 + clen)
            rstart = o + 49 + clen
            if rstart + rlen > o + c.chunk_length:
                raise BagError(f"{where} is corrupt (records overrun the chunk); "
                               f"{recover_hint(self.bag_dir)}")
            if comp == "":
                data = mv[rstart:rstart + rlen]
                which, pstart = 0, rstart
                src = fbuf
            else:
                data = self._decompress(comp, mv[rstart:rstart + rlen], c, where)
                src = np.frombuffer(data, dtype=np.uint8)
                which, pstart = 1, shift
            if self.validate_crc and crc:
                crcs.append((data, crc, where))
            n_rec = len(data)
            if c.message_index_offsets:
                for cid, at in c.message_index_offsets.items():
                    if cid not in self.wanted:
                        continue
                    a = at - base
                    if fbuf[a] != _OP_MESSAGE_INDEX:
                        raise BagError(f"{where}: message index of channel {cid} is corrupt; "
                                       f"{recover_hint(self.bag_dir)}")
                    (alen,) = struct.unpack_from("<I", raw, a + 11)
                    off = np.frombuffer(raw, dtype="<u8", count=alen // 8,
                                        offset=a + 15)[1::2].view(np.int64)
                    if off.size and (off.max() + _MSG_HEAD > n_rec or off.min() < 0):
                        raise BagError(f"{where}: a message index points outside the chunk; "
                                       f"{recover_hint(self.bag_dir)}")
                    found.setdefault(cid, []).append((which, off + pstart, pstart + n_rec))
            else:
                start = rstart if which == 0 else 0
                offs, chans = _scan_records(src, start, start + n_rec, where, self.bag_dir)
                for cid in set(chans.tolist()) & set(self.wanted):
                    found.setdefault(cid, []).append(
                        (which, offs[chans == cid] - start + pstart, pstart + n_rec))
            if which == 1:
                pieces.append(src)
                shift += n_rec
        dbuf = np.concatenate(pieces) if pieces else None
        crc_job = _crc_pool().submit(_first_bad_crc, crcs) if crcs else None
        staged = []
        for cid, lst in found.items():
            part = self.parts[self.wanted[cid]]
            for which in (0, 1):
                sel = [(o, e) for w, o, e in lst if w == which and o.size]
                if not sel:
                    continue
                buf = fbuf if which == 0 else dbuf
                offs = np.concatenate([o for o, _e in sel])
                ends = np.concatenate([np.full(o.size, e, dtype=np.int64) for o, e in sel])
                length = self._check_records(buf, offs, cid, ends)
                staged.append((part, part.stage(buf, offs, length, self.bag_dir,
                                                str(self.path))))
        bad = crc_job.result() if crc_job is not None else None
        if bad is not None:
            raise BagError(f"{bad} fails its CRC check (corrupt data); "
                           f"{recover_hint(self.bag_dir)}")
        for part, st in staged:
            part.commit(st)
        if self.progress:
            self.progress(size)

    def _check_records(self, buf: np.ndarray, offs: np.ndarray, cid: int,
                       ends: np.ndarray) -> np.ndarray:
        """Check the Message records at ``offs`` (opcode, bounds, channel); their lengths."""
        length = _u64(buf, offs + 1)
        bad = (read_at(buf, offs, "u1") != _OP_MESSAGE) | (length < _MSG_HEAD - 9) | \
            (offs + 9 + length > ends) | (read_at(buf, offs + 9, "<u2") != cid)
        if bad.any():
            raise BagError(f"{self.path}: the message record at byte "
                           f"{int(offs[np.argmax(bad)])} of a chunk does not match its index "
                           f"(corrupt); {recover_hint(self.bag_dir)}")
        return length

    def _decompress(self, comp: str, data, c, where: str) -> bytes:
        try:
            if comp == "zstd":
                import zstandard
                return zstandard.ZstdDecompressor().decompress(
                    data, max_output_size=int(c.uncompressed_size))
            if comp == "lz4":
                import lz4.frame
                return lz4.frame.decompress(bytes(data))
        except Exception as exc:  # noqa: BLE001 - any codec failure is a corrupt chunk
            raise BagError(f"{where} cannot be decompressed ({comp}: {exc}); "
                           f"{recover_hint(self.bag_dir)}") from None
        raise BagError(f"{where} uses compression {comp!r}, which this reader does not know")

    def _unchunked(self) -> None:
        """A file with messages but no chunk index: mcap's own linear reader."""
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
        topics = sorted(set(self.wanted.values()))
        per: dict[str, list] = {t: [] for t in topics}
        try:
            with open(self.path, "rb") as fh:
                for _s, ch, m in make_reader(fh).iter_messages(topics=topics,
                                                                log_time_order=False):
                    rec = struct.pack("<BQHIQQ", _OP_MESSAGE, _MSG_HEAD - 9 + len(m.data),
                                      ch.id, m.sequence, m.log_time, m.publish_time) + m.data
                    per[ch.topic].append(rec)
        except (McapError, ValueError, struct.error) as exc:
            raise BagError(f"{self.path} cannot be read ({exc}); "
                           f"{recover_hint(self.bag_dir)}") from None
        for topic, recs in per.items():
            if not recs:
                continue
            buf = np.frombuffer(b"".join(recs), dtype=np.uint8)
            offs = np.cumsum([0] + [len(r) for r in recs[:-1]]).astype(np.int64)
            part = self.parts[topic]
            part.commit(part.stage(buf, offs, _u64(buf, offs + 1), self.bag_dir,
                                   str(self.path)))


def read_topics(bag_dir: str | os.PathLike[str], topics: Mapping[str, str], *,
                validate_crc: bool = True,
                progress: Callable[[int, int], None] | None = None) -> dict[str, TopicData]:
    """Read the messages of ``topics`` ({name: ``pkg/msg/Type``}) from a bag directory.

    Parameters
    ----------
    bag_dir : path
        A rosbag2 MCAP directory (checked as :class:`~seat_common.bag.reader.BagReader` does).
    topics : mapping of str to str
        Topic name -> type name; topics absent from the bag are returned empty.
    validate_crc : bool
        Check each chunk's CRC-32 (default).
    progress : callable, optional
        ``progress(done_bytes, total_bytes)`` after each batch.

    Returns
    -------
    dict of str to TopicData

    Raises
    ------
    BagError
        Missing, empty, truncated or corrupt bag (with a pointer to ``seatstack bag recover``).
    """
    path = Path(bag_dir)
    files = bag_files(path)
    if recorder_was_killed(path) is not None:
        raise BagError(f"bag {path} was not closed: its recorder is still running or was "
                       f"killed; once it is not running, {recover_hint(path)}")
    parts = {t: _Parts(t, ty) for t, ty in topics.items()}
    scans = [_FileScan(f, path, topics, parts, validate_crc, None) for f in files]
    if sum(s.summary.statistics.message_count for s in scans) == 0:
        raise BagError(f"bag {path} holds no messages; record something first")
    total = sum(s.bytes_total() for s in scans)
    done = [0]

    def step(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(min(done[0], total), total)

    for s in scans:
        s.progress = step
        s.run()
    return {t: p.finish() for t, p in parts.items()}

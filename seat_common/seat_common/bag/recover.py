"""Rebuild a bag whose recorder died (SIGKILL, power loss) into a complete, indexed bag.

A file without a valid footer is scanned record by record from the start, without the
summary: every chunk that is whole (and passes its CRC) gives its schemas, channels and
messages; the scan stops at the first truncated or unreadable record. The messages are
written into a new, complete MCAP file (chunk indexes, statistics, summary, footer). The
damaged original is never deleted: it is renamed ``<name>.mcap.corrupt`` (``.corrupt.1``, ...
if taken) next to the rebuilt ``<name>.mcap``. Complete files are left untouched. Finally
``metadata.yaml`` is regenerated from the files.
"""
from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import CRCValidationError, breakup_chunk

from ..errors import BagError
from ._files import MAGIC, bag_files, read_summary
from ._mcapfile import ChannelSpec, McapFile
from .metadata import (
    STATE_KEY,
    BagMetadata,
    FileMetadata,
    TopicMetadata,
    read_metadata,
    render_serialized_metadata,
    write_metadata,
)
from .msgdefs import message_definition
from .qos import offered_qos_yaml, parse_offered_qos

__all__ = ["FileRecovery", "RecoveryReport", "recover"]

_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
_HEADER = struct.Struct("<BQ")


@dataclass(frozen=True)
class FileRecovery:
    """What recovery did to one storage file.

    Attributes
    ----------
    path : Path
        The file in the bag (rebuilt, or untouched if it was complete).
    rebuilt : bool
    original : Path or None
        Where the damaged original was kept (``*.mcap.corrupt``).
    message_count : int
        Messages in the file after recovery.
    topic_counts : dict of str to int
        Messages per topic in the file after recovery.
    bytes_dropped : int
        Bytes of the original that could not be used (truncated tail, bad chunks).
    reason : str
        Why the scan stopped (``""`` for a complete file).
    """

    path: Path
    rebuilt: bool
    original: Path | None
    message_count: int
    topic_counts: dict[str, int]
    bytes_dropped: int
    reason: str = ""


@dataclass(frozen=True)
class RecoveryReport:
    """The outcome of :func:`recover`."""

    bag_dir: Path
    files: tuple[FileRecovery, ...]
    topic_counts: dict[str, int] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(self.topic_counts.values())

    @property
    def bytes_dropped(self) -> int:
        return sum(f.bytes_dropped for f in self.files)

    @property
    def recovered_counts(self) -> dict[str, int]:
        """Messages per topic saved from rebuilt (previously unreadable) files."""
        out: dict[str, int] = {}
        for f in self.files:
            if f.rebuilt:
                for topic, n in f.topic_counts.items():
                    out[topic] = out.get(topic, 0) + n
        return out

    def format(self) -> str:
        """A short human-readable report."""
        lines = [f"Recovered bag {self.bag_dir}"]
        for f in self.files:
            if f.rebuilt:
                lines.append(f"  {f.path.name}: rebuilt, {f.message_count} messages, "
                             f"{f.bytes_dropped} bytes dropped ({f.reason}); original kept "
                             f"as {f.original.name if f.original else '-'}")
            else:
                lines.append(f"  {f.path.name}: complete, {f.message_count} messages, untouched")
        recovered = self.recovered_counts
        for topic, n in self.topic_counts.items():
            lines.append(f"  {topic}: {n} messages ({recovered.get(topic, 0)} recovered)")
        lines.append(f"  total: {self.message_count} messages, {self.bytes_dropped} bytes "
                     "dropped")
        return "\n".join(lines)


class _Scan:
    """Sequential scan of a damaged MCAP file, yielding schemas, channels and messages."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self.good_end = 0
        self.bad_bytes = 0
        self.reason = "end of file"
        self.compression = ""

    def records(self) -> Iterator[Schema | Channel | Message]:
        with open(self.path, "rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                raise BagError(f"{self.path} is not an MCAP file (bad magic); it cannot be "
                               "recovered") from None
            self.good_end = len(MAGIC)
            while True:
                offset = fh.tell()
                head = fh.read(_HEADER.size)
                if len(head) == 0:
                    self.reason = "end of file"
                    return
                if len(head) < _HEADER.size:
                    self.reason = f"truncated record header at byte {offset}"
                    return
                opcode, length = _HEADER.unpack(head)
                if opcode not in _KNOWN_OPCODES:
                    self.reason = f"unknown record opcode {opcode:#x} at byte {offset}"
                    return
                if length > self.size - fh.tell():
                    self.reason = (f"truncated {Opcode(opcode).name} record at byte {offset} "
                                   f"({length} bytes announced, {self.size - fh.tell()} left)")
                    return
                body = fh.read(length)
                if opcode == Opcode.FOOTER:
                    self.good_end = fh.tell()
                    self.reason = "footer"
                    return
                try:
                    items = self._parse(opcode, body)
                except (McapError, CRCValidationError, struct.error, ValueError, EOFError,
                        zlib.error, UnicodeDecodeError, RuntimeError):
                    # A whole record that does not parse (bad CRC, bad compression): drop
                    # it and keep scanning.
                    self.bad_bytes += _HEADER.size + length
                    self.reason = f"unreadable {Opcode(opcode).name} record at byte {offset}"
                    self.good_end = fh.tell()
                    continue
                self.good_end = fh.tell()
                yield from items

    def _parse(self, opcode: int, body: bytes) -> list[Schema | Channel | Message]:
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.SCHEMA:
            return [Schema.read(stream)]
        if opcode == Opcode.CHANNEL:
            return [Channel.read(stream)]
        if opcode == Opcode.MESSAGE:
            return [Message.read(stream, len(body))]
        if opcode == Opcode.CHUNK:
            chunk = Chunk.read(stream)
            if chunk.compression and not self.compression:
                self.compression = chunk.compression
            return [r for r in breakup_chunk(chunk, validate_crc=True)
                    if isinstance(r, (Schema, Channel, Message))]
        return []

    @property
    def bytes_dropped(self) -> int:
        return self.bad_bytes + (self.size - self.good_end)


def _unique(path: Path) -> Path:
    if not path.exists():
        return path
    i = 1
    while path.with_name(f"{path.name}.{i}").exists():
        i += 1
    return path.with_name(f"{path.name}.{i}")


def _fallback_specs(prior: BagMetadata | None) -> list[ChannelSpec]:
    """Channels from a provisional metadata.yaml, for a file whose channel records were lost."""
    if prior is None:
        return []
    specs = []
    for topic in prior.topics:
        try:
            text = message_definition(topic.type)
        except BagError:
            continue
        specs.append(ChannelSpec(topic.name, topic.type, text, {
            "offered_qos_profiles": offered_qos_yaml(topic.offered_qos_profiles),
            "topic_type_hash": topic.type_description_hash}))
    return specs


def _rebuild(path: Path, bag_dir: Path, prior: BagMetadata | None) -> FileRecovery:
    scan = _Scan(path)
    tmp = path.with_name(path.name + ".recovering")
    if tmp.exists():
        tmp.unlink()  # our own leftover from an interrupted recovery; the original is intact
    schemas: dict[int, Schema] = {}
    channel_map: dict[int, int] = {}
    channel_topics: dict[int, str] = {}
    types: dict[str, str] = {}
    counts: dict[str, int] = {}
    fallback = _fallback_specs(prior)
    start: int | None = None
    end: int | None = None
    lost_messages = 0
    records = scan.records()
    pending: list[Schema | Channel | Message] = []
    # Peek for the first chunk's compression before creating the output file.
    for record in records:
        pending.append(record)
        if isinstance(record, Message) or len(pending) > 64:
            break
    out = McapFile(tmp, chunk_size_bytes=1024 * 1024, chunk_duration_ns=2**62,
                   compression=scan.compression or None, fsync=False)
    try:
        def handle(record: Schema | Channel | Message) -> None:
            nonlocal start, end, lost_messages
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.id in channel_map:
                    return
                schema = schemas.get(record.schema_id)
                if schema is None:
                    return
                spec = ChannelSpec(record.topic, schema.name,
                                   schema.data.decode("utf-8", "replace"),
                                   dict(record.metadata), schema.encoding,
                                   record.message_encoding)
                channel_map[record.id] = out.add_channel(spec)
                channel_topics[record.id] = record.topic
                types.setdefault(record.topic, schema.name)
                counts.setdefault(record.topic, 0)
            else:
                new_id = channel_map.get(record.channel_id)
                if new_id is None and 0 < record.channel_id <= len(fallback):
                    spec = fallback[record.channel_id - 1]
                    new_id = channel_map[record.channel_id] = out.add_channel(spec)
                    channel_topics[record.channel_id] = spec.topic
                    types.setdefault(spec.topic, spec.type_name)
                    counts.setdefault(spec.topic, 0)
                if new_id is None:
                    lost_messages += 1
                    return
                out.write(new_id, record.data, record.log_time, record.publish_time,
                          record.sequence)
                topic = channel_topics[record.channel_id]
                counts[topic] += 1
                start = record.log_time if start is None else min(start, record.log_time)
                end = record.log_time if end is None else max(end, record.log_time)

        for record in pending:
            handle(record)
        for record in records:
            handle(record)
        if not channel_map:
            for spec in fallback:
                counts.setdefault(spec.topic, 0)
                types.setdefault(spec.topic, spec.type_name)
                out.add_channel(spec)
        file_meta = FileMetadata(path=path.name, message_count=sum(counts.values()))
        if start is not None:
            file_meta.starting_time_ns, file_meta.duration_ns = start, end - start
        meta = BagMetadata(
            topics=[TopicMetadata(name=t, type=types.get(t, ""), message_count=n)
                    for t, n in counts.items()],
            files=[file_meta], message_count=file_meta.message_count,
            starting_time_ns=file_meta.starting_time_ns, duration_ns=file_meta.duration_ns)
        out.close(render_serialized_metadata(meta))
    except BaseException:
        out.abandon()
        if tmp.exists():
            tmp.unlink()
        raise
    original = _unique(path.with_name(path.name + ".corrupt"))
    os.replace(path, original)
    os.replace(tmp, path)
    reason = scan.reason
    if lost_messages:
        reason += f"; {lost_messages} messages of channels with no definition dropped"
    return FileRecovery(path=path, rebuilt=True, original=original,
                        message_count=sum(counts.values()), topic_counts=counts,
                        bytes_dropped=scan.bytes_dropped, reason=reason)


def _regenerate(bag_dir: Path, files: list[Path], prior: BagMetadata | None) -> BagMetadata:
    topics: dict[str, TopicMetadata] = {}
    entries = []
    for path in files:
        summary = read_summary(path, bag_dir)
        stats = summary.statistics
        assert stats is not None
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            topic = topics.get(channel.topic)
            if topic is None:
                try:
                    qos = parse_offered_qos(channel.metadata.get("offered_qos_profiles"))
                except BagError:
                    qos = []
                topic = topics[channel.topic] = TopicMetadata(
                    name=channel.topic, type=schema.name if schema else "",
                    offered_qos_profiles=qos,
                    serialization_format=channel.message_encoding,
                    type_description_hash=channel.metadata.get("topic_type_hash", ""))
            topic.message_count += stats.channel_message_counts.get(channel_id, 0)
        entry = FileMetadata(path=path.name, message_count=stats.message_count)
        if stats.message_count:
            entry.starting_time_ns = stats.message_start_time
            entry.duration_ns = stats.message_end_time - stats.message_start_time
        entries.append(entry)
    meta = BagMetadata(topics=list(topics.values()), files=entries,
                       message_count=sum(t.message_count for t in topics.values()))
    with_data = [e for e in entries if e.message_count]
    if with_data:
        meta.starting_time_ns = min(e.starting_time_ns for e in with_data)
        meta.duration_ns = max(e.starting_time_ns + e.duration_ns
                               for e in with_data) - meta.starting_time_ns
    if prior is not None and prior.custom_data:
        custom = {k: v for k, v in prior.custom_data.items() if k != STATE_KEY}
        meta.custom_data = custom or None
    return meta


def recover(bag_dir: str | os.PathLike[str]) -> RecoveryReport:
    """Make ``bag_dir`` a complete, indexed bag again after its recorder was killed.

    Parameters
    ----------
    bag_dir : str or Path
        The bag directory (holding ``metadata.yaml`` and ``<name>_N.mcap``).

    Returns
    -------
    RecoveryReport
        Per file: rebuilt or untouched, messages, bytes dropped; per topic: message counts.

    Raises
    ------
    BagError
        If the directory does not exist or holds no ``.mcap`` file, or a file is not MCAP.
    """
    path = Path(bag_dir)
    files = bag_files(path)
    prior = None
    if (path / "metadata.yaml").exists():
        try:
            prior = read_metadata(path)
        except BagError:
            prior = None
    results = []
    for file in files:
        try:
            summary = read_summary(file, path)
        except BagError:
            results.append(_rebuild(file, path, prior))
            continue
        counts: dict[str, int] = {}
        stats = summary.statistics
        assert stats is not None
        for channel_id, channel in summary.channels.items():
            counts[channel.topic] = (counts.get(channel.topic, 0)
                                     + stats.channel_message_counts.get(channel_id, 0))
        results.append(FileRecovery(path=file, rebuilt=False, original=None,
                                    message_count=stats.message_count, topic_counts=counts,
                                    bytes_dropped=0))
    meta = _regenerate(path, files, prior)
    try:
        write_metadata(path, meta)
    except OSError as exc:
        raise BagError(f"cannot write {path / 'metadata.yaml'}: {exc.strerror}") from None
    return RecoveryReport(bag_dir=path, files=tuple(results),
                          topic_counts={t.name: t.message_count for t in meta.topics})

"""What ``ros2 bag info`` shows about a bag directory, read from the MCAP summaries.

Each file's summary (statistics, channels, schemas) is read, so a file whose recorder was
killed (no footer) is reported as such, with the remedy ``seatstack bag recover DIR``.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import BagError
from ._files import bag_files, read_summary, recorder_was_killed, recover_hint
from .metadata import METADATA_FILE, read_metadata

__all__ = ["TopicInfo", "FileInfo", "BagInfo", "bag_info", "format_info"]


@dataclass(frozen=True)
class TopicInfo:
    """One topic: ``name``, ``type`` (``pkg/msg/Type``), ``message_count``,
    ``serialization_format`` (``cdr``) and ``rate_hz`` (messages over the bag's duration)."""

    name: str
    type: str
    message_count: int
    serialization_format: str
    rate_hz: float


@dataclass(frozen=True)
class FileInfo:
    """One storage file: path, size in bytes, message count, first/last log time (int ns)."""

    path: Path
    size_bytes: int
    message_count: int
    start_ns: int
    end_ns: int


@dataclass(frozen=True)
class BagInfo:
    """A bag directory's content; times are integer nanoseconds since the Unix epoch."""

    bag_dir: Path
    files: tuple[FileInfo, ...]
    storage_identifier: str
    ros_distro: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[TopicInfo, ...]

    @property
    def size_bytes(self) -> int:
        return sum(f.size_bytes for f in self.files)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def topic_counts(self) -> dict[str, int]:
        return {t.name: t.message_count for t in self.topics}


def bag_info(bag_dir: str | os.PathLike[str]) -> BagInfo:
    """Inspect ``bag_dir``.

    Raises
    ------
    BagError
        Missing directory, no ``.mcap`` file, a truncated or corrupt file (the message says
        to run ``seatstack bag recover DIR``), a bag that was never closed, or no message.
    """
    path = Path(bag_dir)
    files = bag_files(path)
    if recorder_was_killed(path) is not None:
        raise BagError(f"bag {path} was not closed: its recorder is still running or was "
                       f"killed; once it is not running, {recover_hint(path)}") from None
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    formats: dict[str, str] = {}
    file_infos = []
    for file in files:
        summary = read_summary(file, path)
        stats = summary.statistics
        assert stats is not None
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            types.setdefault(channel.topic, schema.name if schema else "")
            formats.setdefault(channel.topic, channel.message_encoding)
            counts[channel.topic] = (counts.get(channel.topic, 0)
                                     + stats.channel_message_counts.get(channel_id, 0))
        file_infos.append(FileInfo(path=file, size_bytes=file.stat().st_size,
                                   message_count=stats.message_count,
                                   start_ns=stats.message_start_time,
                                   end_ns=stats.message_end_time))
    total = sum(counts.values())
    if total == 0:
        raise BagError(f"bag {path} holds no messages (topics: "
                       f"{', '.join(sorted(types)) or 'none'}); record something first"
                       ) from None
    with_data = [f for f in file_infos if f.message_count]
    start = min(f.start_ns for f in with_data)
    end = max(f.end_ns for f in with_data)
    duration_s = (end - start) / 1e9
    topics = tuple(
        TopicInfo(name=name, type=types[name], message_count=counts[name],
                  serialization_format=formats[name],
                  rate_hz=(counts[name] / duration_s) if duration_s > 0 else 0.0)
        for name in types)
    distro = ""
    if (path / METADATA_FILE).exists():
        try:
            distro = read_metadata(path).ros_distro
        except BagError:
            distro = ""
    return BagInfo(bag_dir=path, files=tuple(file_infos), storage_identifier="mcap",
                   ros_distro=distro, start_ns=start, end_ns=end, message_count=total,
                   topics=topics)


def _size(num: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if num < 1024 or unit == "GiB":
            return f"{num:.0f} {unit}" if unit == "B" else f"{num:.1f} {unit}"
        num /= 1024
    return f"{num:.1f} TiB"  # pragma: no cover


def _stamp(ns: int) -> str:
    sec, frac = divmod(ns, 1_000_000_000)
    text = time.strftime("%b %d %Y %H:%M:%S", time.localtime(sec))
    return f"{text}.{frac:09d} ({sec}.{frac:09d})"


def format_info(info: BagInfo) -> str:
    """The ``ros2 bag info`` layout, plus a ``Rate`` per topic."""
    label = 19
    lines = [""]
    names = [f.path.name for f in info.files]
    lines.append(f"{'Files:':<{label}}{names[0]}")
    lines.extend(f"{'':<{label}}{n}" for n in names[1:])
    lines.append(f"{'Bag size:':<{label}}{_size(info.size_bytes)}")
    lines.append(f"{'Storage id:':<{label}}{info.storage_identifier}")
    lines.append(f"{'ROS Distro:':<{label}}{info.ros_distro or 'unknown'}")
    lines.append(f"{'Duration:':<{label}}{info.duration_ns / 1e9:.9f}s")
    lines.append(f"{'Start:':<{label}}{_stamp(info.start_ns)}")
    lines.append(f"{'End:':<{label}}{_stamp(info.end_ns)}")
    lines.append(f"{'Messages:':<{label}}{info.message_count}")
    width = max(len(t.name) for t in info.topics)
    twidth = max(len(t.type) for t in info.topics)
    for i, t in enumerate(info.topics):
        head = "Topic information: " if i == 0 else " " * label
        lines.append(f"{head}Topic: {t.name:<{width}} | Type: {t.type:<{twidth}} | "
                     f"Count: {t.message_count} | Serialization Format: "
                     f"{t.serialization_format} | Rate: {t.rate_hz:.1f} Hz")
    return "\n".join(lines)

"""``metadata.yaml`` of a rosbag2 (Jazzy, version 9) bag directory: values, render, parse.

The rendering reproduces what ``yaml-cpp`` emits for ``ros2 bag record -s mcap`` in Jazzy:
block style, two-space indentation, sequences indented under their key, empty strings as
``""``, an empty ``custom_data`` as ``~``. Times are integer nanoseconds since the Unix epoch
and durations integer nanoseconds, as rosbag2 writes them. A bag with no message has
``starting_time`` ``2**63 - 1`` (rosbag2 starts from ``nanoseconds::max()``).
"""
from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import BagError
from .qos import QosProfile, parse_offered_qos

__all__ = [
    "METADATA_FILE",
    "METADATA_VERSION",
    "NO_START_NS",
    "STATE_KEY",
    "TopicMetadata",
    "FileMetadata",
    "BagMetadata",
    "render_metadata",
    "read_metadata",
    "write_metadata",
]

METADATA_FILE = "metadata.yaml"
#: rosbag2 metadata version written by Jazzy.
METADATA_VERSION = 9
#: rosbag2's starting time before any message (``std::chrono::nanoseconds::max()``).
NO_START_NS = 9223372036854775807
#: ``custom_data`` key marking a bag still being recorded (written at open, dropped at close).
STATE_KEY = "seatstack.recording_state"


@dataclass
class TopicMetadata:
    """One entry of ``topics_with_message_count``.

    Parameters
    ----------
    name : str
        Topic name, e.g. ``/seat/imu``.
    type : str
        ``pkg/msg/Type``.
    offered_qos_profiles : list of QosProfile
        What the publishers offered.
    message_count : int
        Messages recorded on the topic.
    serialization_format : str
        ``cdr``.
    type_description_hash : str
        ``RIHS01_...`` or ``""``.
    """

    name: str
    type: str
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    message_count: int = 0
    serialization_format: str = "cdr"
    type_description_hash: str = ""


@dataclass
class FileMetadata:
    """One entry of ``files``: a storage file, its first log time and span (integer ns)."""

    path: str
    starting_time_ns: int = NO_START_NS
    duration_ns: int = 0
    message_count: int = 0


@dataclass
class BagMetadata:
    """The ``rosbag2_bagfile_information`` mapping."""

    topics: list[TopicMetadata] = field(default_factory=list)
    files: list[FileMetadata] = field(default_factory=list)
    starting_time_ns: int = NO_START_NS
    duration_ns: int = 0
    message_count: int = 0
    storage_identifier: str = "mcap"
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict[str, str] | None = None
    ros_distro: str = "jazzy"
    version: int = METADATA_VERSION

    @property
    def relative_file_paths(self) -> list[str]:
        """File names relative to the bag directory, in order."""
        return [f.path for f in self.files]

    def to_dict(self) -> dict[str, Any]:
        """The inner mapping, in rosbag2's key order (for YAML dumping or comparison)."""
        return {
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": self.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type,
                        "serialization_format": t.serialization_format,
                        "offered_qos_profiles": [q.to_dict() for q in t.offered_qos_profiles],
                        "type_description_hash": t.type_description_hash,
                    },
                    "message_count": t.message_count,
                }
                for t in self.topics
            ],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": self.relative_file_paths,
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                    "duration": {"nanoseconds": f.duration_ns},
                    "message_count": f.message_count,
                }
                for f in self.files
            ],
            "custom_data": dict(self.custom_data) if self.custom_data else None,
            "ros_distro": self.ros_distro,
        }


_PLAIN_RE = re.compile(r"^[A-Za-z0-9_/][A-Za-z0-9_/.\-]*$")
_YAML_WORDS = frozenset({"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"})


def _scalar(value: Any) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if text == "":
        return '""'
    if (_PLAIN_RE.match(text) and text.lower() not in _YAML_WORDS
            and not re.match(r"^[-+]?(\d|\.\d)", text)):
        return text
    return json.dumps(text, ensure_ascii=False)


def _emit(value: Any, indent: int, lines: list[str], prefix: str) -> None:
    """Emit ``value`` (a mapping) with ``prefix`` before its first key (for ``- ``)."""
    pad = " " * indent
    first = True
    for key, item in value.items():
        lead = prefix if first else pad
        first = False
        if isinstance(item, Mapping) and item:
            lines.append(f"{lead}{key}:")
            _emit(item, indent + 2, lines, " " * (indent + 2))
        elif isinstance(item, list) and item:
            lines.append(f"{lead}{key}:")
            for element in item:
                if isinstance(element, Mapping):
                    _emit(element, indent + 4, lines, " " * (indent + 2) + "- ")
                else:
                    lines.append(f"{' ' * (indent + 2)}- {_scalar(element)}")
        elif isinstance(item, list):
            lines.append(f"{lead}{key}: []")
        elif isinstance(item, Mapping):
            lines.append(f"{lead}{key}: ~")
        else:
            lines.append(f"{lead}{key}: {_scalar(item)}")


def render_metadata(metadata: BagMetadata) -> str:
    """``metadata.yaml`` text for ``metadata``, laid out as rosbag2 Jazzy writes it."""
    lines = ["rosbag2_bagfile_information:"]
    _emit(metadata.to_dict(), 2, lines, "  ")
    return "\n".join(lines)


def render_serialized_metadata(metadata: BagMetadata) -> str:
    """The inner mapping only: what rosbag2 stores in the MCAP ``rosbag2`` metadata record."""
    lines: list[str] = []
    _emit(metadata.to_dict(), 0, lines, "")
    return "\n".join(lines)


def write_metadata(bag_dir: Path, metadata: BagMetadata) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (temp file, fsync, rename, fsync dir)."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_name(METADATA_FILE + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(render_metadata(metadata))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return path
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
    return path


def _ns(node: Any, key: str) -> int:
    try:
        return int(node[key])
    except (KeyError, TypeError, ValueError):
        raise BagError(f"metadata field {key!r} is missing or not an integer in {node!r}"
                       ) from None


def read_metadata(bag_dir: Path) -> BagMetadata:
    """Parse ``bag_dir/metadata.yaml`` (rosbag2 versions 5 to 9).

    Raises
    ------
    BagError
        If the file is missing, not YAML or lacks rosbag2 keys.
    """
    path = Path(bag_dir) / METADATA_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BagError(f"{path} does not exist") from None
    except (OSError, yaml.YAMLError) as exc:
        raise BagError(f"{path} cannot be read as YAML: {exc}") from None
    try:
        info = data["rosbag2_bagfile_information"]
        topics = [
            TopicMetadata(
                name=str(t["topic_metadata"]["name"]),
                type=str(t["topic_metadata"]["type"]),
                offered_qos_profiles=parse_offered_qos(
                    t["topic_metadata"].get("offered_qos_profiles")),
                message_count=int(t.get("message_count", 0)),
                serialization_format=str(t["topic_metadata"].get("serialization_format", "cdr")),
                type_description_hash=str(
                    t["topic_metadata"].get("type_description_hash", "") or ""),
            )
            for t in info.get("topics_with_message_count") or []
        ]
        files = [
            FileMetadata(path=str(f["path"]),
                         starting_time_ns=_ns(f["starting_time"], "nanoseconds_since_epoch"),
                         duration_ns=_ns(f["duration"], "nanoseconds"),
                         message_count=int(f["message_count"]))
            for f in info.get("files") or []
        ]
        if not files:
            files = [FileMetadata(path=str(p)) for p in info.get("relative_file_paths") or []]
        custom = info.get("custom_data")
        return BagMetadata(
            topics=topics, files=files,
            starting_time_ns=_ns(info["starting_time"], "nanoseconds_since_epoch"),
            duration_ns=_ns(info["duration"], "nanoseconds"),
            message_count=int(info["message_count"]),
            storage_identifier=str(info["storage_identifier"]),
            compression_format=str(info.get("compression_format", "") or ""),
            compression_mode=str(info.get("compression_mode", "") or ""),
            custom_data={str(k): str(v) for k, v in custom.items()} if custom else None,
            ros_distro=str(info.get("ros_distro", "") or ""),
            version=int(info["version"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(f"{path} is not rosbag2 metadata (bad or missing key {exc})") from None

"""The ``recorder``'s parameters as plain values (no rclpy), for the node and the launcher.

:data:`RECORDER_PARAMS` is the one specification: the node declares its ROS parameters from
it (``seat_common.node.declare_params``: descriptors with these ranges, read-only) and the
launcher validates params files with it (``seatstack.launch.graph``, ``spec_ref``).
:func:`check_params` holds the rules a :class:`ParamSpec` cannot express; both call it.
This module imports no rclpy, so the launcher can read it before any node starts.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from seat_common.bag import STORAGE_PRESETS
from seat_common.bag.msgdefs import normalize_type_name
from seat_common.bag.writer import MIN_SPLIT_SIZE_BYTES
from seat_common.paramspec import RT_PARAMS, ParamSpec, ParamSpecError
from seat_common.errors import BagError
from seat_telemetry.errors import TelemetryError

__all__ = ["RECORDER_PARAMS", "ALL_TOPICS", "DEFAULT_STORAGE_PRESET", "TopicRequest",
           "parse_topics", "check_params"]

#: ``topics`` entry meaning every topic that has a publisher (as ``ros2 bag record -a``); it
#: is the default, since a ROS string-array parameter cannot be declared empty
ALL_TOPICS = "*"

#: the recorder's default chunk compression: zstd at mcap's ``Default`` level (3), the
#: smallest bag for a negligible CPU cost; docs/recording.md "Compression" has the figures
DEFAULT_STORAGE_PRESET = "zstd_default"

RECORDER_PARAMS = (
    ParamSpec("bag_dir", "", "bag directory to create (must not exist or be empty); "
              "empty: bags/rosbag2_<date-time>"),
    ParamSpec("topics", (ALL_TOPICS,), "topics to record: '/name' (type from the graph) or "
              "'/name:pkg/msg/Type' (type checked against the graph); ['*'] or []: every "
              "topic with a publisher"),
    ParamSpec("max_bag_size", 0, f"split files at this size; 0: never, else at least "
              f"{MIN_SPLIT_SIZE_BYTES} (as rosbag2)", "bytes", lo=0),
    ParamSpec("max_bag_duration", 0.0, "split files after this much data; 0: never", "s",
              lo=0.0),
    ParamSpec("chunk_duration", 0.5, "longest span of data held in memory, the most a crash "
              "can lose", "s", lo=0.001),
    ParamSpec("storage_preset_profile", DEFAULT_STORAGE_PRESET,
              "chunk compression (docs/recording.md): "
              + "; ".join(f"{p.name}: {p.summary}" for p in STORAGE_PRESETS.values()),
              choices=tuple(STORAGE_PRESETS)),
) + RT_PARAMS


@dataclass(frozen=True)
class TopicRequest:
    """A topic to record: ``name`` and, optionally, the expected ``pkg/msg/Type``."""

    name: str
    type_name: str | None = None


def parse_topics(entries: Iterable[str]) -> list[TopicRequest]:
    """Parse the ``topics`` parameter (``/name`` or ``/name:pkg/msg/Type`` items); ``[]`` or
    ``['*']`` (:data:`ALL_TOPICS`): every topic, returned as ``[]``.

    Raises
    ------
    TelemetryError
        For a name that is not absolute, a bad type, a duplicate, or ``*`` among names.
    """
    entries = list(entries)
    if entries == [ALL_TOPICS]:
        return []
    out: list[TopicRequest] = []
    seen: set[str] = set()
    for entry in entries:
        name, _, type_name = str(entry).strip().partition(":")
        name = name.strip()
        if name == ALL_TOPICS:
            raise TelemetryError(f"topics entry {entry!r}: '{ALL_TOPICS}' (every topic) must be "
                              "the only entry") from None
        if not name.startswith("/") or len(name) < 2 or " " in name:
            raise TelemetryError(f"topics entry {entry!r}: the topic must be an absolute name like "
                              "'/seat/imu' (optionally ':pkg/msg/Type')") from None
        if name in seen:
            raise TelemetryError(f"topics entry {entry!r}: {name} is listed twice") from None
        seen.add(name)
        try:
            typ = normalize_type_name(type_name.strip()) if type_name.strip() else None
        except BagError as exc:
            raise TelemetryError(f"topics entry {entry!r}: {exc}") from None
        out.append(TopicRequest(name, typ))
    return out


def check_params(values: Mapping[str, Any], where: str = "recorder") -> list[TopicRequest]:
    """The rules :data:`RECORDER_PARAMS` cannot express, for values that passed it (a missing
    key: its default). Returns the topics to record (``[]``: every topic).

    Called by the node at start-up and by the launcher on the params it builds.

    Raises
    ------
    ParamSpecError
        One line naming the parameter: ``max_bag_size`` between 1 and 1023, or a bad
        ``topics`` entry.
    """
    size = values.get("max_bag_size", 0)
    if 0 < size < MIN_SPLIT_SIZE_BYTES:
        raise ParamSpecError(f"{where}: parameter max_bag_size must be 0 (never split) or at "
                             f"least {MIN_SPLIT_SIZE_BYTES} bytes (rosbag2's minimum split "
                             f"size), got {size!r}")
    try:
        return parse_topics(values.get("topics", (ALL_TOPICS,)))
    except TelemetryError as exc:
        raise ParamSpecError(f"{where}: {exc}") from None

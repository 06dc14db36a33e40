"""QoS profiles in the YAML form rosbag2 (Jazzy, metadata version 9) stores them.

rosbag2 keeps, per topic, the list of QoS profiles the publishers *offered* when it
subscribed. It appears twice:

- in each MCAP channel's metadata under ``offered_qos_profiles``, as a YAML string
  (``yaml-cpp``'s ``Dump`` of a sequence), see :func:`offered_qos_yaml`;
- in ``metadata.yaml`` as a nested YAML list (version 9), see :meth:`QosProfile.to_dict`.

Policies are written by name (``keep_last``, ``reliable``, ``transient_local``,
``automatic``, ...; ``unknown`` when the middleware does not report it, which is what Fast DDS
gives for a remote publisher's history). Durations are ``{sec, nsec}``; "infinite" is
``{sec: 9223372036, nsec: 854775807}`` (``RMW_DURATION_INFINITE``). Everything here is built
from plain values (names or the rmw enum integers, durations in integer nanoseconds), so no
rclpy is needed: the recorder converts what ``get_publishers_info_by_topic`` reports.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import yaml

from ..errors import BagError

__all__ = [
    "INFINITE_NS",
    "QosProfile",
    "offered_qos_yaml",
    "parse_offered_qos",
    "adapt_request_to_offers",
]

#: ``RMW_DURATION_INFINITE`` in nanoseconds (2**63 - 1).
INFINITE_NS = 9223372036854775807

# rmw enum values (rmw/types.h, Jazzy) -> rosbag2 names (rmw_qos_*_policy_to_str).
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 2: "unknown", 3: "manual_by_topic",
               4: "unknown", 5: "best_available"}


def _policy(kind: str, table: dict[int, str], value: Any) -> str:
    if isinstance(value, bool):
        raise BagError(f"QoS {kind} {value!r} is not a policy name or rmw enum value") from None
    if isinstance(value, int):
        try:
            return table[value]
        except KeyError:
            raise BagError(
                f"QoS {kind} {value!r} is not an rmw enum value; expected one of "
                f"{sorted(table)}") from None
    name = str(getattr(value, "name", value)).strip().lower()
    if name not in set(table.values()):
        raise BagError(
            f"QoS {kind} {value!r} is unknown; expected one of "
            f"{sorted(set(table.values()))}") from None
    return name


def _duration_ns(kind: str, value: Any) -> int:
    if isinstance(value, Mapping):
        try:
            value = int(value["sec"]) * 1_000_000_000 + int(value["nsec"])
        except (KeyError, TypeError, ValueError):
            raise BagError(f"QoS {kind} {value!r} is not {{sec, nsec}}") from None
    elif hasattr(value, "nanoseconds"):
        value = value.nanoseconds
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise BagError(f"QoS {kind} {value!r} is not a non-negative integer of nanoseconds"
                       ) from None
    return min(int(value), INFINITE_NS)


def _split_ns(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile, with plain values.

    Parameters
    ----------
    history, reliability, durability, liveliness : str or int
        Policy names as rosbag2 writes them (``"keep_last"``, ``"reliable"``, ...), an enum
        member whose ``name`` is one (``"RELIABLE"``), or the rmw enum integer.
    depth : int
        History depth (0 when unknown).
    deadline_ns, lifespan_ns, liveliness_lease_duration_ns : int
        Durations in integer nanoseconds; :data:`INFINITE_NS` means infinite. A ``{sec,
        nsec}`` mapping or an object with ``.nanoseconds`` (rclpy ``Duration``) is accepted.
    avoid_ros_namespace_conventions : bool
    """

    history: str = "unknown"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "history", _policy("history", _HISTORY, self.history))
        set_(self, "reliability", _policy("reliability", _RELIABILITY, self.reliability))
        set_(self, "durability", _policy("durability", _DURABILITY, self.durability))
        set_(self, "liveliness", _policy("liveliness", _LIVELINESS, self.liveliness))
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            raise BagError(f"QoS depth {self.depth!r} is not a non-negative integer") from None
        set_(self, "deadline_ns", _duration_ns("deadline", self.deadline_ns))
        set_(self, "lifespan_ns", _duration_ns("lifespan", self.lifespan_ns))
        set_(self, "liveliness_lease_duration_ns",
             _duration_ns("liveliness_lease_duration", self.liveliness_lease_duration_ns))
        set_(self, "avoid_ros_namespace_conventions", bool(self.avoid_ros_namespace_conventions))

    def to_dict(self) -> dict[str, Any]:
        """The profile as rosbag2 v9 writes it (all nine keys, in rosbag2's order)."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _split_ns(self.deadline_ns),
            "lifespan": _split_ns(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _split_ns(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> QosProfile:
        """Read a profile written by rosbag2 (v9 names, or the integers of v8 and older)."""
        try:
            return cls(
                history=data["history"], depth=int(data["depth"]),
                reliability=data["reliability"], durability=data["durability"],
                deadline_ns=data["deadline"], lifespan_ns=data["lifespan"],
                liveliness=data["liveliness"],
                liveliness_lease_duration_ns=data["liveliness_lease_duration"],
                avoid_ros_namespace_conventions=data["avoid_ros_namespace_conventions"])
        except (KeyError, TypeError) as exc:
            raise BagError(f"QoS profile {dict(data)!r} lacks key {exc}") from None

    @classmethod
    def from_qos(cls, profile: Any) -> QosProfile:
        """The profile of an rclpy ``QoSProfile`` (a publisher's ``qos_profile``, or what
        ``get_publishers_info_by_topic`` reports), read by its attributes: enum policies,
        ``Duration`` lifespans. No rclpy import here."""
        return cls(
            history=int(profile.history), depth=int(profile.depth),
            reliability=int(profile.reliability), durability=int(profile.durability),
            deadline_ns=profile.deadline.nanoseconds, lifespan_ns=profile.lifespan.nanoseconds,
            liveliness=int(profile.liveliness),
            liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
            avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))

    @classmethod
    def coerce(cls, value: QosProfile | Mapping[str, Any]) -> QosProfile:
        """Accept a :class:`QosProfile` or a rosbag2-style mapping."""
        if isinstance(value, QosProfile):
            return value
        if isinstance(value, Mapping):
            return cls.from_dict(value)
        raise BagError(f"{value!r} is not a QoS profile (QosProfile or mapping)") from None


def _dump_mapping(data: Mapping[str, Any], indent: int) -> list[str]:
    pad = " " * indent
    lines = []
    for key, value in data.items():
        if isinstance(value, Mapping):
            lines.append(f"{pad}{key}:")
            lines.extend(_dump_mapping(value, indent + 2))
        elif isinstance(value, bool):
            lines.append(f"{pad}{key}: {'true' if value else 'false'}")
        else:
            lines.append(f"{pad}{key}: {value}")
    return lines


def offered_qos_yaml(profiles: Iterable[QosProfile | Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel-metadata string rosbag2 Jazzy writes.

    A block YAML sequence, one item per offered profile (``yaml-cpp`` ``Dump`` layout, no
    trailing newline), or ``"[]"`` for no profiles.
    """
    items = [QosProfile.coerce(p).to_dict() for p in profiles]
    if not items:
        return "[]"
    lines: list[str] = []
    for item in items:
        body = _dump_mapping(item, 2)
        body[0] = "- " + body[0][2:]
        lines.extend(body)
    return "\n".join(lines)


def parse_offered_qos(value: str | Iterable[Mapping[str, Any]] | None) -> list[QosProfile]:
    """Parse ``offered_qos_profiles`` from channel metadata (string) or metadata.yaml (list)."""
    if value is None or value == "":
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagError(f"offered_qos_profiles is not YAML: {exc}") from None
        if value is None:
            return []
    if not isinstance(value, list):
        raise BagError(f"offered_qos_profiles {value!r} is not a list") from None
    return [QosProfile.coerce(item) for item in value]


def adapt_request_to_offers(offers: Iterable[QosProfile]) -> tuple[str, str]:
    """(reliability, durability) a recorder should request, as rosbag2 chooses them.

    Reliable only if every publisher offers reliable (a reliable reader does not match a
    best-effort writer); transient_local only if every publisher offers it. No offers:
    ``("reliable", "volatile")``.
    """
    offers = list(offers)
    if not offers:
        return "reliable", "volatile"
    reliability = ("reliable" if all(o.reliability == "reliable" for o in offers)
                   else "best_effort")
    durability = ("transient_local" if all(o.durability == "transient_local" for o in offers)
                  else "volatile")
    return reliability, durability

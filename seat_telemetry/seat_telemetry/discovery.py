"""Which topics the recorder subscribes, and with which type, without ROS.

The recorder node polls the graph; these rules decide from what it finds:
:func:`pending_requests` (what is still to subscribe), :func:`other_publishers` (its own
publishers aside), :func:`choose_type` (the type to record), :func:`message_class` (the
Python class of that type).
"""
from __future__ import annotations

import importlib
from collections.abc import Iterable, Sequence
from typing import Any

from seat_common.bag.msgdefs import normalize_type_name

from .errors import TelemetryError
from .nodes.recorder_params import TopicRequest

__all__ = ["pending_requests", "other_publishers", "choose_type", "message_class"]


def pending_requests(requests: Sequence[TopicRequest], recorded: Iterable[str],
                     graph_topics: Iterable[str]) -> list[TopicRequest]:
    """The topics still to subscribe: the requested ones not yet recorded, or with no
    request (record everything) every topic of the graph not yet recorded, hidden ones
    (a name part starting with ``_``) aside."""
    recorded = set(recorded)
    if requests:
        return [r for r in requests if r.name not in recorded]
    return [TopicRequest(name) for name in graph_topics
            if name not in recorded and "/_" not in name]


def choose_type(requested: str | None, offered: Iterable[str]) -> tuple[str | None, str]:
    """The type to record a topic with, from the types its publishers offer: the requested
    one if offered, else the one type all offer. Returns ``(type, '')`` or ``(None, why
    not)``."""
    types = sorted(set(offered))
    type_name = requested or (types[0] if len(types) == 1 else None)
    if type_name is None or type_name not in types:
        return None, (f"publishers offer {', '.join(types)}, expected "
                      f"{requested or 'one type'}")
    return type_name, ""


def other_publishers(infos: Iterable[Any], node_name: str, namespace: str) -> list[Any]:
    """The endpoint infos (``node_name``, ``node_namespace``, ``topic_type``, ...) of the
    publishers that are not the node ``namespace``/``node_name`` itself."""
    return [i for i in infos
            if not (i.node_name == node_name and i.node_namespace == namespace)]


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type``; TelemetryError naming the package if missing."""
    pkg, ns, name = normalize_type_name(type_name).split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError):
        raise TelemetryError(f"message type {type_name} is not installed for Python (no "
                             f"{pkg}.{ns}.{name}); install the {pkg} package") from None

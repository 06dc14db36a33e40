"""Which publisher may command the seat (no rclpy): the plant pins its controller.

A plant (the simulator, the actuator driver) takes commands only from the one publisher it
was brought up with, identified by its endpoint GID (16 bytes with rmw_fastrtps: the DDS
writer GUID, as ``get_publishers_info_by_topic`` reports it and as the message info of each
taken sample carries it). The GID is either given (``command_publisher_gid``) or pinned
from the graph at bring-up, once exactly one publisher is on the command topic. Every other
publisher is a *stranger*: its commands are refused (never applied) and counted, and the
plant reports an ERROR naming it while it is on the graph, but keeps applying the
controller's commands. Before the pin nothing is admitted.

When the pinned publisher has left the graph (a restarted controller has a new GID) and
exactly one publisher remains, that one is pinned (not for a given GID). This is not DDS
Security: a process that forges the controller's GUID passes (docs/safety.md).
"""
from __future__ import annotations

from seat_common.paramspec import ParamSpec

__all__ = ["PublisherPin", "parse_gid", "GID_BYTES", "PIN_PARAM", "READER_DEPTH"]

#: the endpoint GID size of this rmw (rmw's RMW_GID_STORAGE_SIZE, Jazzy)
GID_BYTES = 16
#: Samples the plant's command reader keeps: a keep-last reader's depth is shared by all
#: writers, so with depth 1 each of a stranger's samples pushed out the controller's answer
#: not yet taken (measured: a lockstep drive stalled 10 s per lost answer). The plant takes
#: every pending sample at each step and the rules keep the newest answer, so a deeper
#: queue never applies a stale command; a stranger must now send this many samples between
#: two takes to push one out (a flood still can: docs/safety.md).
READER_DEPTH = 64


#: the plants' parameter: the controller's GID given at bring-up ("" = pin from the graph)
PIN_PARAM = ParamSpec("command_publisher_gid", "",
                      "accept commands only from this publisher GID (32 hex digits; '' = the "
                      "only command publisher at bring-up)", allow_empty=True)


def parse_gid(text: str, name: str = "command_publisher_gid") -> bytes | None:
    """A GID given as hex (32 digits, ``.`` or ``:`` separators allowed); "" = none.

    Raises ValueError naming ``name`` for anything else."""
    t = text.strip().replace(".", "").replace(":", "")
    if not t:
        return None
    try:
        gid = bytes.fromhex(t)
    except ValueError:
        gid = b""
    if len(gid) != GID_BYTES:
        raise ValueError(f"{name} must be {2 * GID_BYTES} hex digits, got {text!r}")
    return gid


class PublisherPin:
    """The pinned controller's GID and the strangers the graph shows beside it.

    ``gid``: the pinned GID (None: not yet pinned); ``node``: its node's name;
    ``strangers``: ``{gid: node name}`` of the other publishers the graph listed last;
    ``appeared``: how many times a stranger appeared; ``repins``: pins after the first.
    """

    def __init__(self, gid: bytes | None = None) -> None:
        self.gid = gid
        self.fixed = gid is not None
        self.node = ""
        self.strangers: dict[bytes, str] = {}
        self.appeared = 0
        self.repins = 0

    def observe(self, publishers: list[tuple[bytes, str]]) -> str:
        """The command topic's publishers as the graph lists them now, ``[(gid, node)]``.
        Returns what changed: "pinned", "repinned", "stranger" (a new stranger), "gone"
        (no stranger left) or ""."""
        event = ""
        gids = {g: n for g, n in publishers}
        if self.gid is not None and self.gid in gids:
            self.node = gids[self.gid]
        elif len(gids) == 1 and (self.gid is None or not self.fixed):
            event = "repinned" if self.gid is not None else "pinned"
            self.repins += self.gid is not None
            (self.gid, self.node), = gids.items()
        strangers = {g: n for g, n in gids.items() if g != self.gid}
        if set(strangers) - set(self.strangers):
            self.appeared += 1
            event = event or "stranger"
        elif self.strangers and not strangers:
            event = event or "gone"
        self.strangers = strangers
        return event

    def admit(self, gid: bytes) -> bool:
        """True if a sample from ``gid`` is the pinned controller's."""
        return gid == self.gid

    def names(self) -> str:
        """The strangers' node names, sorted, comma-separated ("" if none)."""
        return ", ".join(sorted(self.strangers.values()))

    def error(self, topic: str) -> str:
        """The status text while a stranger is on the graph ("" while none is)."""
        if not self.strangers:
            return ""
        return (f"foreign publisher on {topic} ({self.names()}): its commands are refused; "
                f"applying {self.node or 'the pinned controller'}'s only")

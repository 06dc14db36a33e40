"""``seatstack bag play``: republish a bag onto live ROS topics with its recorded timing.

As ``ros2 bag play``: messages go out in log-time order, spaced by their recorded log times
divided by ``rate``, as the recorded CDR bytes (no deserialisation). ``topics`` selects a
subset, ``remap`` renames (``/old=/new``), ``clock`` also publishes /clock (rosgraph_msgs
Clock, at ``clock_hz``) with the bag's time so nodes with use_sim_time follow it.
QoS: reliable, depth 1000, and transient-local for the road (as the graph offers it).
Lossless for reliable subscribers: every 250 messages, and at the end, the player waits until
they have acknowledged what it sent (a slow subscriber slows the playback, never loses a
message; best-effort subscribers are not waited for).
"""
from __future__ import annotations

import importlib
import time
from pathlib import Path

from seat_common.bag.reader import BagReader
from .errors import BagError

__all__ = ["play"]


def _msg_class(type_name: str):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


#: every this many messages, wait until the reliable subscribers have acknowledged them
#: (well below the publishers' depth of 1000), at most _FLUSH_S [s]
_FLUSH_EVERY = 250
_FLUSH_S = 30.0


def play(bag_dir: str | Path, *, rate: float = 1.0, topics: list[str] | None = None,
         remap: dict[str, str] | None = None, clock: bool = False, clock_hz: float = 100.0,
         wait_for_subscribers_s: float = 0.0, progress=None) -> dict[str, int]:
    """Play the bag; returns messages published per (output) topic."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from seat_common.node import flush_publishers

    if not (rate > 0):
        raise BagError(f"--rate must be > 0, got {rate!r}")
    reader = BagReader(bag_dir)
    wanted = list(reader.topics) if not topics else topics
    missing = sorted(set(wanted) - set(reader.topics))
    if missing:
        raise BagError(f"bag {str(bag_dir)!r} has no topic {missing[0]!r} (topics: "
                       f"{', '.join(sorted(reader.topics))})")
    remap = remap or {}
    rclpy.init()
    counts: dict[str, int] = {}
    try:
        node = rclpy.create_node("seatstack_bag_player")
        pubs = {}
        for t in wanted:
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL
                                         if t.endswith("road/profile")
                                         else DurabilityPolicy.VOLATILE))
            out = remap.get(t, t)
            pubs[t] = (node.create_publisher(_msg_class(reader.topics[t]), out, qos), out)
            counts[out] = 0
        clock_pub = node.create_publisher(Clock, "/clock", 10) if clock else None
        deadline = time.monotonic() + wait_for_subscribers_s
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() > 0 for p, _ in pubs.values()):
            time.sleep(0.05)
        t_bag0 = None
        sent = 0
        t_wall0 = time.monotonic()
        next_clock = 0.0
        for m in reader.messages(wanted):
            if t_bag0 is None:
                t_bag0 = m.log_time_ns
            due = t_wall0 + (m.log_time_ns - t_bag0) * 1e-9 / rate
            now = time.monotonic()
            if due > now:
                time.sleep(due - now)
            pub, out = pubs[m.topic]
            pub.publish(m.data)            # raw CDR, as recorded
            counts[out] += 1
            sent += 1
            if sent % _FLUSH_EVERY == 0:
                # flow control: a subscriber that falls behind slows the playback down
                # instead of losing messages (each publisher keeps 1000 of them)
                flush_publishers([p for p, _ in pubs.values()], timeout_s=_FLUSH_S)
            if clock_pub is not None and time.monotonic() >= next_clock:
                c = Clock()
                c.clock.sec, c.clock.nanosec = divmod(m.log_time_ns, 1_000_000_000)
                clock_pub.publish(c)
                next_clock = time.monotonic() + 1.0 / clock_hz
            if progress is not None:
                progress(m.log_time_ns - t_bag0)
        # every reliable subscriber has all of it before the publishers go away
        flush_publishers([p for p, _ in pubs.values()], timeout_s=_FLUSH_S)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return counts

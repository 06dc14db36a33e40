"""``recorder``: record ROS 2 topics into a rosbag2-compatible, crash-safe MCAP bag.

Run it as a process::

    recorder --ros-args -p bag_dir:=bags/drive1 \\
        -p topics:="['/seat/imu', '/seat/state:sensor_msgs/msg/JointState']"
    python -m seat_telemetry.nodes.recorder_node --ros-args -p bag_dir:=... -p topics:="[...]"

Parameters (all read-only for the life of the bag), declared from
:data:`seat_telemetry.nodes.recorder_params.RECORDER_PARAMS`, the specs the launcher validates
params files with, and checked by its ``check_params`` as the launcher does:

- ``bag_dir`` (string): bag directory to create; it must not exist or be empty. Empty:
  ``bags/rosbag2_YYYY_MM_DD-HH_MM_SS``.
- ``topics`` (string array): ``/name`` (type taken from the graph) or ``/name:pkg/msg/Type``
  (type checked against the graph). ``['*']`` (the default) or ``[]``: every topic that has
  a publisher, as ``ros2 bag record -a``.
- ``max_bag_size`` (integer, bytes): split files at this size; 0 = never, else >= 1024.
- ``max_bag_duration`` (seconds, >= 0): split files after this much data; 0 = never.
- ``chunk_duration`` (seconds, >= 0.001): the longest span of data held in memory, so the
  most a SIGKILL can lose (default 0.5 s).

An integer is accepted for the two durations (``-p max_bag_duration:=60``). A bad value:
one ``ERROR:`` line naming the parameter, exit code 2, nothing created (``run_node``).

Design: a topic is subscribed when its first publisher appears (the graph is polled every
0.1 s), with the QoS rosbag2 would request (reliable only if every publisher offers reliable,
transient_local only if all offer it; KEEP_LAST 10000). Subscriptions are ``raw=True`` and
hidden from the executor: one bag thread wakes every ``_TAKE_PERIOD_S`` (20 ms), takes
every pending message (CDR bytes and the middleware's timestamps) of every subscription and
writes them to the bag, topic by topic in batches (:meth:`BagWriter.write_many`), and fsyncs
each chunk. No executor timer, no hand-over between threads per message: the executor thread
only discovers topics and publishes diagnostics. ``log_time`` is the middleware's receive
timestamp, ``publish_time`` the publisher's source timestamp (both system clock, integer ns).

Run by ``seat_common.node.run_node`` like every node, or with others in one process by
``run_nodes`` (``seatstack.nodes.composed``, ``seatstack.nodes.ancillary``). SIGINT/SIGTERM
(``run_nodes``' handlers, not rclpy's: the context stays valid): stop spinning, then
:meth:`RecorderNode.on_exit` drains the DDS queues and closes the bag completely; exit 0.
A failed write (disk full) sets ``finished``: the bag is closed, exit code 1.
"""
from __future__ import annotations

import collections
import importlib
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from seat_common.bag import BagWriter
from seat_common.bag.msgdefs import normalize_type_name
from seat_common.bag.qos import QosProfile as OfferedQos
from seat_common.bag.qos import adapt_request_to_offers
from seat_common.node import (ERROR, OK, WARN, Diagnostics, StartupError, apply_rt_params,
                              declare_params, run_node)
from seat_common.paramspec import ParamSpecError
from seat_common.polling import hide_from_executor
from seat_common.errors import BagError
from seat_telemetry.errors import TelemetryError

from .recorder_params import RECORDER_PARAMS, TopicRequest, check_params, parse_topics

__all__ = ["RecorderNode", "RECORDER_PARAMS", "TopicRequest", "parse_topics", "take_raw",
           "take_raw_batch", "offered_qos", "message_class", "main", "QUEUE_DEPTH"]

#: History depth of every recording subscription (messages buffered by DDS per topic): about
#: 10 s of a 1 kHz topic, to ride out a stall of the recorder (disk, scheduling).
QUEUE_DEPTH = 10000
#: Period of the bag thread [s]: it takes every pending message of every topic, then
#: sleeps. 20 ms is ~20 messages per 1 kHz topic per batch; the DDS queues hold 10 s.
_TAKE_PERIOD_S = 0.02
#: Most messages one batch takes from one subscription before moving on.
_DRAIN_LIMIT = 20000
_DISCOVERY_PERIOD_S = 0.1
_DIAGNOSTICS_PERIOD_S = 1.0


def take_raw(subscription: Any) -> tuple[bytes, dict[str, Any]] | None:
    """Take one pending message from a ``raw=True`` subscription, outside the executor.

    Returns ``(cdr_bytes, message_info)`` or ``None`` if nothing is pending. This and
    :func:`take_raw_batch` are the one use of rclpy internals in the recorder
    (``Subscription.handle.take_message``, what the executor itself calls);
    ``tests/test_recorder_ros.py::test_take_raw_seam`` fails if a new rclpy changes it.
    """
    with subscription.handle:
        return subscription.handle.take_message(subscription.msg_type, subscription.raw)


def take_raw_batch(subscription: Any, limit: int, datas: list, recv_ns: list, src_ns: list,
                   seqs: list) -> int:
    """Take up to ``limit`` pending messages of a ``raw=True`` subscription (as
    :func:`take_raw`, the handle held once for all): append each one's CDR bytes, receive
    and source timestamps [ns] and publication sequence number (0 if unknown) to the lists.
    Returns how many were taken."""
    h = subscription.handle
    take, mt, raw = h.take_message, subscription.msg_type, subscription.raw
    add_d, add_r, add_s, add_q = datas.append, recv_ns.append, src_ns.append, seqs.append
    n = 0
    with h:
        while n < limit:
            r = take(mt, raw)
            if r is None:
                break
            data, info = r
            add_d(data)
            add_r(info.get("received_timestamp", 0))
            add_s(info.get("source_timestamp", 0))
            add_q(info.get("publication_sequence_number", 0))
            n += 1
    return n


def offered_qos(profile: Any) -> OfferedQos:
    """Plain :class:`seat_common.bag.qos.QosProfile` from an rclpy ``QoSProfile``."""
    return OfferedQos.from_qos(profile)


@dataclass(frozen=True)
class _AddTopic:
    index: int
    name: str
    type_name: str
    offers: tuple[OfferedQos, ...]
    type_hash: str
    subscription: Any = None


@dataclass
class _Stats:
    written: list[int] = field(default_factory=list)
    #: per topic, messages already synced to disk (see BagWriter.durable_counts)
    on_disk: list[int] = field(default_factory=list)
    gaps: list[int] = field(default_factory=list)
    payload_bytes: int = 0
    write_errors: int = 0
    error: str = ""


class _BagThread(threading.Thread):
    """Takes every pending message of every subscription and writes it; owns the BagWriter.

    New topics come through ``registrations`` (from the executor thread): each is added to
    the bag before any of its messages is taken. ``stop_when_empty``: take what is left,
    close the bag, end.
    """

    def __init__(self, bag: BagWriter, registrations: collections.deque, stats: _Stats,
                 single_publisher: list[bool]) -> None:
        super().__init__(name="recorder-bag-writer", daemon=True)
        self.bag = bag
        self.registrations = registrations
        self.stats = stats
        self.single_publisher = single_publisher
        self.stop_when_empty = threading.Event()
        self.failed = threading.Event()
        self.received = 0                 # messages taken (read by the executor thread)
        self._subs: list[Any] = []
        self._last_seq: list[int] = []

    def run(self) -> None:
        bag = self.bag
        try:
            while True:
                last_round = self.stop_when_empty.is_set()
                t0 = time.monotonic()
                self._register()
                self._take_all()
                if last_round:                 # what was pending when asked to stop: all of
                    while self._take_all():    # it (a batch is _DRAIN_LIMIT per topic)
                        pass
                    break
                if bag.flush_due():
                    self.stats.on_disk = bag.durable_counts()
                self.stop_when_empty.wait(max(0.0, _TAKE_PERIOD_S - (time.monotonic() - t0)))
        except (OSError, BagError) as exc:
            self.stats.write_errors += 1
            self.stats.error = str(exc)
            self.failed.set()
        except Exception as exc:  # noqa: BLE001  (an rclpy take error): stop, say why
            self.stats.error = f"{type(exc).__name__}: {exc}"
            self.failed.set()
        finally:
            try:
                bag.close()
            except (OSError, BagError) as exc:
                self.stats.error = self.stats.error or str(exc)
                self.failed.set()

    def _register(self) -> None:
        while self.registrations:
            item = self.registrations.popleft()
            topic_id = self.bag.add_topic(item.name, item.type_name, offered_qos=item.offers,
                                          type_hash=item.type_hash or None)
            assert topic_id == item.index
            self.stats.written.append(0)
            self.stats.gaps.append(0)
            self._last_seq.append(0)
            self._subs.append(item.subscription)

    def _take_all(self) -> int:
        """One batch per topic: take, write, count. Returns the messages taken."""
        stats, bag = self.stats, self.bag
        total = 0
        for index, sub in enumerate(self._subs):
            datas: list[bytes] = []
            recv: list[int] = []
            src: list[int] = []
            seqs: list[int] = []
            n = take_raw_batch(sub, _DRAIN_LIMIT, datas, recv, src, seqs)
            if not n:
                continue
            if 0 in recv:                     # the middleware gave no receive time
                now = time.time_ns()
                recv = [r or now for r in recv]
            bag.write_many(index, datas, recv, src, seqs)
            total += n
            stats.written[index] += n
            stats.payload_bytes += sum(map(len, datas))
            self._count_gaps(index, seqs)
        if total:
            stats.on_disk = bag.durable_counts()
        self.received += total
        return total

    def _count_gaps(self, index: int, seqs: list[int]) -> None:
        """Sequence numbers skipped by the topic's single publisher (a restarted publisher,
        whose numbers start again, counts none)."""
        last = self._last_seq[index]
        if seqs[0] == last + 1 and seqs[-1] - seqs[0] == len(seqs) - 1:
            self._last_seq[index] = seqs[-1]  # the usual batch: consecutive
            return
        gaps = 0
        for seq in seqs:
            if seq:
                if last and seq > last + 1:
                    gaps += seq - last - 1
                last = seq
        self._last_seq[index] = last
        if gaps and self.single_publisher[index]:
            self.stats.gaps[index] += gaps


def _default_bag_dir() -> str:
    return os.path.join("bags", time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))


class RecorderNode(Node):
    """The ``recorder`` node (see the module docstring for parameters and behaviour)."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare and check the parameters, create the bag, start the bag thread.

        Raises
        ------
        StartupError
            A bad parameter or bag directory (one line naming it; ``run_node`` prints it as
            ``ERROR:`` and exits 2). Nothing has been created then.
        """
        super().__init__("recorder", **kwargs)
        cfg = declare_params(self, RECORDER_PARAMS)       # read-only, ranges from the specs
        try:
            self._requests = check_params(cfg, self.get_name())   # as the launcher does
        except ParamSpecError as exc:
            raise StartupError(str(exc)) from None
        self.cfg = cfg
        # the real-time profile gives the recorder's middleware threads SCHED_FIFO (below the
        # loop processes'): a receive thread preempted while it holds a shared-memory port
        # stalls the plant's publish into that port (docs/performance.md)
        apply_rt_params(self, cfg, thread=False)
        self._record_all = not self._requests
        try:
            self.bag = BagWriter(
                cfg["bag_dir"] or _default_bag_dir(), max_bag_size_bytes=cfg["max_bag_size"],
                max_bag_duration_s=cfg["max_bag_duration"],
                chunk_duration_s=cfg["chunk_duration"],
                storage_preset=cfg["storage_preset_profile"])
            self.bag.open()
        except BagError as exc:
            raise StartupError(f"{self.get_name()}: {exc}") from None
        self.exit_code = 0

        self._registrations: collections.deque = collections.deque()
        self._closed: int | None = None          # exit code once closed
        self._stats = _Stats()
        self._single_publisher: list[bool] = []
        self._subs: list[Any] = []
        self._names: list[str] = []
        self._warned: set[str] = set()
        self._thread = _BagThread(self.bag, self._registrations, self._stats,
                                  self._single_publisher)
        self._thread.start()
        self.diag = Diagnostics(self)
        self._discovery = self.create_timer(_DISCOVERY_PERIOD_S, self._discover)
        self._diag_timer = self.create_timer(_DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        what = "all topics" if self._record_all else ", ".join(r.name for r in self._requests)
        self.get_logger().info(f"recording {what} into {self.bag.bag_dir} (storage preset "
                               f"{cfg['storage_preset_profile']})")
        if cfg["storage_preset_profile"] == "zstd_small":
            self.get_logger().warning(
                "storage preset zstd_small (zstd 19) takes a whole core at the graph's 1 kHz "
                "rates and drops messages (docs/recording.md 'Compression'); it is meant for "
                "converting bags afterwards, zstd_default is the recorder's choice")
        self._discover()

    # -- discovery (executor thread) ------------------------------------------------------
    def _wanted(self) -> list[TopicRequest]:
        if not self._record_all:
            return [r for r in self._requests if r.name not in self._names]
        hidden = ("/_", )
        return [TopicRequest(name) for name, _ in self.get_topic_names_and_types()
                if name not in self._names and not any(h in name for h in hidden)]

    def _discover(self) -> None:
        for request in self._wanted():
            infos = [i for i in self.get_publishers_info_by_topic(request.name)
                     if not (i.node_name == self.get_name()
                             and i.node_namespace == self.get_namespace())]
            if not infos:
                continue
            types = sorted({i.topic_type for i in infos})
            type_name = request.type_name or (types[0] if len(types) == 1 else None)
            if type_name is None or type_name not in types:
                self._warn_once(request.name, f"not recording {request.name}: publishers offer "
                                f"{', '.join(types)}, expected {request.type_name or 'one type'}")
                continue
            try:
                msg_class = message_class(type_name)
            except TelemetryError as exc:
                self._warn_once(request.name, f"not recording {request.name}: {exc}")
                continue
            matching = [i for i in infos if i.topic_type == type_name]
            offers = tuple(offered_qos(i.qos_profile) for i in matching)
            self._subscribe(request.name, type_name, msg_class, offers,
                            str(matching[0].topic_type_hash))
        for index, sub in enumerate(self._subs):
            self._single_publisher[index] = sub.get_publisher_count() == 1
        if not self._record_all and len(self._names) == len(self._requests):
            self._discovery.cancel()
            self._discovery = self.create_timer(1.0, self._refresh_publisher_counts)

    def _refresh_publisher_counts(self) -> None:
        for index, sub in enumerate(self._subs):
            self._single_publisher[index] = sub.get_publisher_count() == 1

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _subscribe(self, name: str, type_name: str, msg_class: type,
                   offers: tuple[OfferedQos, ...], type_hash: str) -> None:
        reliability, durability = adapt_request_to_offers(offers)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
            reliability=(ReliabilityPolicy.RELIABLE if reliability == "reliable"
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local"
                        else DurabilityPolicy.VOLATILE))
        index = len(self._subs)
        if not type_hash.startswith("RIHS01_"):
            type_hash = ""
        self._single_publisher.append(len(offers) == 1)
        # Polled by the bag thread, not called back (see _BagThread): it takes everything
        # waiting on every subscription in one go, so the cost is per batch, not per message.
        sub = self.create_subscription(msg_class, name, lambda *_a: None, qos, raw=True)
        hide_from_executor(self, sub)
        # the bag thread adds the topic to the bag before it takes any of its messages
        self._registrations.append(_AddTopic(index, name, type_name, offers, type_hash, sub))
        self._subs.append(sub)
        self._names.append(name)
        self.get_logger().info(f"recording {name} ({type_name}, {reliability}, {durability})")

    @property
    def received(self) -> int:
        """Messages taken from the middleware so far."""
        return self._thread.received

    # -- diagnostics ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        stats = self._stats
        written = list(stats.written)
        on_disk = list(stats.on_disk)
        gaps = list(stats.gaps)
        drops = sum(gaps) + stats.write_errors
        if stats.error:
            level, message = ERROR, f"write failed: {stats.error}"
        elif drops:
            level, message = WARN, f"{drops} messages dropped"
        else:
            level, message = OK, f"recording {len(written)} topics"
        values: dict[str, object] = {
            "messages_written": sum(written), "bytes_written": stats.payload_bytes,
            "drops": drops, "topics_pending": len(self._registrations),
            "files": len(self.bag.files)}
        for index, name in enumerate(self._names[:len(written)]):
            values[f"{name} messages"] = written[index]
            values[f"{name} on disk"] = on_disk[index] if index < len(on_disk) else 0
            values[f"{name} drops"] = gaps[index]
        self.diag.publish(level, message, values, name=f"recorder: {self.bag.bag_dir}")

    # -- shutdown -------------------------------------------------------------------------
    @property
    def failed(self) -> bool:
        """True once writing failed (disk full, I/O error); the bag was closed."""
        return self._thread.failed.is_set()

    @property
    def finished(self) -> bool:
        """``run_nodes`` stops spinning once writing failed (the bag thread closed the bag)."""
        return self.failed

    def drain(self, quiet_s: float = 0.2, limit_s: float = 3.0) -> None:
        """Wait until the bag thread took no message for ``quiet_s`` (at most ``limit_s``),
        so nothing already delivered to the DDS readers is left behind when the bag closes.
        (The bag thread takes the messages itself: no spinning is needed.)"""
        deadline = time.monotonic() + limit_s
        last, quiet_since = self.received, time.monotonic()
        while time.monotonic() < deadline and not self.failed:
            time.sleep(0.02)
            if self.received != last:
                last, quiet_since = self.received, time.monotonic()
            elif time.monotonic() - quiet_since >= quiet_s:
                break

    def on_exit(self) -> None:
        """``run_nodes``, after SIGINT/SIGTERM, the end of another node's work or a failed
        write: drain the DDS queues, close the bag completely (``exit_code`` 1 if writing
        failed). Alone (``run_node``) or with other nodes in one process."""
        if self._closed is None and not self.failed and self.context.ok():
            self.drain()
        self.close()

    def close(self) -> int:
        """Stop recording, write everything pending, close the bag; return the exit code.
        A second call only returns the exit code."""
        if self._closed is not None:
            return self._closed
        for timer in (self._discovery, self._diag_timer):
            timer.cancel()
        self._thread.stop_when_empty.set()     # takes what is left, then closes the bag
        self._thread.join()
        for sub in self._subs:
            sub.destroy()            # hidden from the node's list (seat_common.polling)
        self._subs = []
        summary = self.bag.summary()
        if self._stats.error:
            self.get_logger().error(f"recording failed: {self._stats.error}")
            self._closed = 1
            self.exit_code = 1
            return 1
        self.get_logger().info(
            f"closed {summary.bag_dir}: {summary.message_count} messages in "
            f"{len(summary.files)} file(s)")
        self._closed = 0
        return 0


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type``; TelemetryError naming the package if missing."""
    pkg, ns, name = normalize_type_name(type_name).split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError):
        raise TelemetryError(f"message type {type_name} is not installed for Python (no "
                          f"{pkg}.{ns}.{name}); install the {pkg} package") from None


def main(args: list[str] | None = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; return the exit code (0: bag closed, 1: writing
    failed, 2: bad parameter or bag directory).

    ``run_node``'s own SIGINT/SIGTERM handlers (not rclpy's, which would shut the context
    down at once and lose the messages still queued in the DDS readers) stop the spinning;
    :meth:`RecorderNode.on_exit` then drains the queues and closes the bag.
    """
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())

"""``recorder``: record ROS 2 topics into a rosbag2-compatible, crash-safe MCAP bag.

Run it as a process::

    recorder --ros-args -p bag_dir:=bags/drive1 \\
        -p topics:="['/seat/imu', '/seat/state:sensor_msgs/msg/JointState']"
    python -m seat_telemetry.nodes.recorder_node --ros-args -p bag_dir:=... -p topics:="[...]"

Parameters (read-only for the life of the bag): :data:`.recorder_params.RECORDER_PARAMS`
(``bag_dir``, ``topics``, ``max_bag_size``, ``max_bag_duration``, ``chunk_duration``,
``storage_preset_profile``), the specs the launcher validates params files with, checked by
its ``check_params`` as the launcher does. A bad value: one ``ERROR:`` line naming the
parameter, exit code 2, nothing created (``run_node``).

Design: a topic is subscribed when its first publisher appears (the graph is polled every
0.1 s), with the QoS rosbag2 would request (reliable only if every publisher offers reliable,
transient_local only if all offer it; KEEP_LAST 10000). Subscriptions are ``raw=True`` and
hidden from the executor: the bag thread (:class:`seat_telemetry.batching.BagPump`, no ROS)
takes every pending message of every subscription every 20 ms through
:func:`take_raw_batch` and writes them in batches; the :class:`BagWriter` splits the files
and fsyncs each chunk. The executor thread only discovers topics and publishes diagnostics.
``log_time`` is the middleware's receive timestamp, ``publish_time`` the publisher's source
timestamp (both system clock, integer ns).

Run by ``seat_common.node.run_node`` like every node, or with others in one process by
``run_nodes`` (``seatstack.nodes.composed``, ``seatstack.nodes.ancillary``). SIGINT/SIGTERM
(``run_nodes``' handlers, not rclpy's: the context stays valid): stop spinning, then
:meth:`RecorderNode.on_exit` drains the DDS queues and closes the bag completely; exit 0.
A failed write (disk full) sets ``finished``: the bag is closed, exit code 1.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from seat_common.bag import BagWriter
from seat_common.bag.qos import QosProfile as OfferedQos
from seat_common.bag.qos import adapt_request_to_offers
from seat_common.node import (ERROR, OK, WARN, Diagnostics, StartupError, apply_rt_params,
                              declare_params, run_node)
from seat_common.paramspec import ParamSpecError
from seat_common.polling import hide_from_executor
from seat_common.errors import BagError
from seat_telemetry.batching import BagPump, recorder_report, wait_until_quiet
from seat_telemetry.discovery import (choose_type, message_class, other_publishers,
                                      pending_requests)
from seat_telemetry.errors import TelemetryError

from .recorder_params import RECORDER_PARAMS, TopicRequest, check_params, parse_topics

__all__ = ["RecorderNode", "RECORDER_PARAMS", "TopicRequest", "parse_topics", "take_raw",
           "take_raw_batch", "offered_qos", "message_class", "main", "QUEUE_DEPTH"]

#: History depth of every recording subscription (messages buffered by DDS per topic): about
#: 10 s of a 1 kHz topic, to ride out a stall of the recorder (disk, scheduling).
QUEUE_DEPTH = 10000
_DISCOVERY_PERIOD_S = 0.1
_DIAGNOSTICS_PERIOD_S = 1.0
_LEVELS = {"OK": OK, "WARN": WARN, "ERROR": ERROR}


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

        self._closed: int | None = None          # exit code once closed
        self._subs: list[Any] = []
        self._names: list[str] = []
        self._warned: set[str] = set()
        self._pump = BagPump(self.bag, take_raw_batch)   # the bag thread
        self._pump.start()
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
    def _discover(self) -> None:
        graph = ([] if not self._record_all else
                 [name for name, _ in self.get_topic_names_and_types()])
        for request in pending_requests(self._requests, self._names, graph):
            infos = other_publishers(self.get_publishers_info_by_topic(request.name),
                                     self.get_name(), self.get_namespace())
            if not infos:
                continue
            type_name, why = choose_type(request.type_name, (i.topic_type for i in infos))
            if type_name is None:
                self._warn_once(request.name, f"not recording {request.name}: {why}")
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
        self._refresh_publisher_counts()
        if not self._record_all and len(self._names) == len(self._requests):
            self._discovery.cancel()
            self._discovery = self.create_timer(1.0, self._refresh_publisher_counts)

    def _refresh_publisher_counts(self) -> None:
        for index, sub in enumerate(self._subs):
            self._pump.single_publisher[index] = sub.get_publisher_count() == 1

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
        # Polled by the bag thread, not called back (BagPump): it takes everything waiting
        # on every subscription in one go, so the cost is per batch, not per message.
        sub = self.create_subscription(msg_class, name, lambda *_a: None, qos, raw=True)
        hide_from_executor(self, sub)
        # the bag thread adds the topic to the bag before it takes any of its messages
        self._pump.add_topic(name, type_name, offers, type_hash, sub)
        self._subs.append(sub)
        self._names.append(name)
        self.get_logger().info(f"recording {name} ({type_name}, {reliability}, {durability})")

    @property
    def received(self) -> int:
        """Messages taken from the middleware so far."""
        return self._pump.received

    # -- diagnostics ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        r = recorder_report(self._pump.stats, self._names,
                            topics_pending=len(self._pump.registrations),
                            files=len(self.bag.files))
        self.diag.publish(_LEVELS[r.level], r.message, r.values,
                          name=f"recorder: {self.bag.bag_dir}")

    # -- shutdown -------------------------------------------------------------------------
    @property
    def failed(self) -> bool:
        """True once writing failed (disk full, I/O error); the bag was closed."""
        return self._pump.failed.is_set()

    @property
    def finished(self) -> bool:
        """``run_nodes`` stops spinning once writing failed (the bag thread closed the bag)."""
        return self.failed

    def drain(self, quiet_s: float = 0.2, limit_s: float = 3.0) -> None:
        """Wait until the bag thread took no message for ``quiet_s`` (at most ``limit_s``),
        so nothing already delivered to the DDS readers is left behind when the bag closes.
        (The bag thread takes the messages itself: no spinning is needed.)"""
        wait_until_quiet(lambda: self.received, lambda: self.failed, quiet_s=quiet_s,
                         limit_s=limit_s)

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
        self._pump.finish()                    # takes what is left, then closes the bag
        for sub in self._subs:
            sub.destroy()            # hidden from the node's list (seat_common.polling)
        self._subs = []
        summary = self.bag.summary()
        if self._pump.stats.error:
            self.get_logger().error(f"recording failed: {self._pump.stats.error}")
            self._closed = 1
            self.exit_code = 1
            return 1
        self.get_logger().info(
            f"closed {summary.bag_dir}: {summary.message_count} messages in "
            f"{len(summary.files)} file(s)")
        self._closed = 0
        return 0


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

"""``foxglove_bridge``: the graph's topics, live, over the Foxglove WebSocket protocol.

``seatstack run --live`` starts it; alone: ``python -m seat_telemetry.nodes.bridge_node`` or the
``foxglove_bridge`` executable of the colcon workspace. The Foxglove app connects to
``ws://127.0.0.1:8765`` (docs/live.md). Built on the Foxglove SDK (``foxglove-sdk``): it runs
the server (protocol, subscriptions, per-client queues) in its own native threads.

What it does:

* Every topic of the graph becomes a channel, with its ``ros2msg`` schema as the bags carry
  it (``seat_common.bag.msgdefs``) and ``cdr`` encoding: the raw CDR bytes of each message
  are forwarded as they came off DDS, nothing is converted in Python.
* A ROS subscription exists only while a client subscribes to its channel: with no viewer
  connected the bridge takes no message at all. Subscriptions are BEST_EFFORT (never
  back-pressure the plant's reliable writers) and polled by one forwarding thread, hidden
  from the executor (as the recorder's).
* The 1 kHz topics (``decimated_topics``) are forwarded at ``max_rate_hz`` (100 Hz): each
  has a depth-1 queue, and the thread takes the newest sample once per period. Other topics
  are forwarded in full, taken in batches once per period.
* Read-only: the server offers no capability (no client publish, parameters or services);
  a client's advertise or publish gets a protocol error. The node publishes only its
  ``/diagnostics`` (and rclpy's own ``/rosout`` and ``/parameter_events``). It listens on 127.0.0.1 unless ``host`` says otherwise (``--network``).

Parameters: :data:`seat_telemetry.nodes.bridge_params.BRIDGE_PARAMS`.
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove.websocket import ServerListener
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from seat_common.bag.msgdefs import message_definition
from seat_common.node import (ERROR, OK, Diagnostics, StartupError, apply_rt_params,
                              declare_params, run_node)
from seat_common.paramspec import ParamSpecError
from seat_common.polling import hide_from_executor
from seat_common.errors import BagError
from seat_telemetry.errors import TelemetryError

from .bridge_params import BRIDGE_PARAMS, check_params
from .recorder_node import message_class, take_raw, take_raw_batch

__all__ = ["BridgeNode", "main"]

#: depth of the queue of a topic forwarded in full (1 Hz diagnostics from many nodes, road
#: chunks, 10 Hz metrics: far more than arrive in one period)
_FULL_DEPTH = 200
#: period of the forwarding thread when nothing is decimated (max_rate_hz 0) [s]
_FULL_PERIOD_S = 0.02


@dataclass
class _Topic:
    """A graph topic the bridge serves: its channel, and its subscription while wanted."""

    name: str
    type_name: str
    channel: Any                 # foxglove.Channel
    decimated: bool
    msg_class: Any = None        # its rclpy message class
    sub: Any = None              # rclpy Subscription (raw), only while a client subscribes
    forwarded: int = 0


class _Listener(ServerListener):
    """Foxglove server callbacks (called on the SDK's threads): the client subscriptions
    open now, counted (the SDK calls ``on_unsubscribe`` for each of a client that drops its
    connection). Client publish is not offered, so the SDK never calls the client-channel
    callbacks; their defaults do nothing."""

    def __init__(self) -> None:
        self.subscribes = 0

    def on_subscribe(self, client, channel) -> None:
        self.subscribes += 1

    def on_unsubscribe(self, client, channel) -> None:
        self.subscribes -= 1


class BridgeNode(Node):
    """The ``foxglove_bridge`` node (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("foxglove_bridge", **kwargs)
        cfg = declare_params(self, BRIDGE_PARAMS)
        try:
            check_params(cfg, self.get_name())
        except ParamSpecError as exc:
            raise StartupError(str(exc)) from None
        self.cfg = cfg
        # nice +10 and SCHED_FIFO 50 middleware threads, as the recorder (graph.rt_profile),
        # before the SDK starts its threads: they inherit the nice value
        apply_rt_params(self, cfg, thread=False)
        self._fg = foxglove
        self.listener = _Listener()
        try:
            self.server = foxglove.start_server(
                name="seatstack", host=cfg["host"], port=cfg["port"], capabilities=[],
                server_listener=self.listener)
        except Exception as exc:   # the SDK raises its own error types (port in use, ...)
            raise StartupError(f"{self.get_name()}: cannot serve on ws://{cfg['host']}:"
                               f"{cfg['port']}: {exc}") from None
        self.url = f"ws://{cfg['host']}:{self.server.port}"
        ns = self.get_namespace().rstrip("/")
        self._decimated = {t if t.startswith("/") else f"{ns}/{t}"
                           for t in cfg["decimated_topics"]}
        self._rate = float(cfg["max_rate_hz"])
        self._period = 1.0 / self._rate if self._rate > 0 else _FULL_PERIOD_S
        self._topics: dict[str, _Topic] = {}
        self._skipped: set[str] = set()
        self._lock = threading.Lock()          # the active subscriptions, shared with _forward
        self._active: list[_Topic] = []
        self._stop = threading.Event()
        self._wake = threading.Event()         # set when the first subscription is made
        self.forward_error: str | None = None  # why the forwarding thread stopped
        self._thread = threading.Thread(target=self._forward, name="bridge-forward",
                                        daemon=True)
        self._thread.start()
        self.diag = Diagnostics(self)
        self._timer = self.create_timer(cfg["discovery_period_s"], self._discover)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"Foxglove WebSocket server on {self.url} (read-only: no client publish, "
            f"parameters or services); 1 kHz topics at "
            f"{f'{self._rate:g} Hz' if self._rate > 0 else 'full rate'}")
        self._discover()

    # -- executor thread: channels and subscriptions --------------------------------------
    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._topics or name in self._skipped:
                continue
            if len(types) != 1:
                self._skip(name, f"publishers offer several types ({', '.join(types)})")
                continue
            try:
                schema = message_definition(types[0])
                msg_class = message_class(types[0])
            except (BagError, TelemetryError) as exc:
                self._skip(name, str(exc))
                continue
            channel = self._fg.Channel(name, message_encoding="cdr", schema=self._fg.Schema(
                name=types[0], encoding="ros2msg", data=schema.encode()))
            self._topics[name] = _Topic(name, types[0], channel, name in self._decimated,
                                        msg_class)
        for topic in self._topics.values():
            wanted = topic.channel.has_sinks()
            if wanted and topic.sub is None:
                self._subscribe(topic)
            elif not wanted and topic.sub is not None:
                self._unsubscribe(topic)

    def _skip(self, name: str, why: str) -> None:
        self._skipped.add(name)
        self.get_logger().warning(f"not serving {name}: {why}")

    def _subscribe(self, topic: _Topic) -> None:
        decimate = topic.decimated and self._rate > 0
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if decimate else _FULL_DEPTH,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        sub = self.create_subscription(topic.msg_class, topic.name, lambda *_a: None, qos,
                                       raw=True)
        hide_from_executor(self, sub)
        with self._lock:
            topic.sub = sub
            self._active.append(topic)
        self._wake.set()

    def _unsubscribe(self, topic: _Topic) -> None:
        with self._lock:                       # never while the thread takes from it
            self._active.remove(topic)
            sub, topic.sub = topic.sub, None
        sub.destroy()       # hidden from the node's list: destroy_subscription would not

    # -- forwarding thread ----------------------------------------------------------------
    def _forward(self) -> None:
        """Once per period: the newest sample of each decimated topic, everything pending of
        the others, each logged to its channel with its receive time. Idle (no wake-ups)
        while no client subscribes. An error ends forwarding, says why in the log, and
        turns the node's /diagnostics to ERROR."""
        try:
            self._forward_loop()
        except Exception as exc:  # noqa: BLE001  (an rclpy take or SDK error)
            self.forward_error = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"forwarding stopped: {self.forward_error}")

    def _forward_loop(self) -> None:
        period = self._period
        next_t = time.monotonic()
        datas: list = []
        recv: list = []
        src: list = []
        seqs: list = []
        while not self._stop.is_set():
            if not self._active:
                self._wake.clear()
                if not self._active:
                    self._wake.wait(1.0)
                next_t = time.monotonic()
                continue
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:                  # fell behind (suspended): start afresh
                next_t, delay = time.monotonic(), 0.0
            if delay > 0 and self._stop.wait(delay):
                break
            with self._lock:
                for topic in self._active:
                    if topic.decimated and self._rate > 0:
                        r = take_raw(topic.sub)
                        if r is not None:
                            topic.channel.log(r[0], log_time=r[1].get("received_timestamp")
                                              or time.time_ns())
                            topic.forwarded += 1
                        continue
                    n = take_raw_batch(topic.sub, _FULL_DEPTH, datas, recv, src, seqs)
                    for data, t_ns in zip(datas, recv):
                        topic.channel.log(data, log_time=t_ns or time.time_ns())
                    topic.forwarded += n
                    for buf in (datas, recv, src, seqs):
                        buf.clear()

    # -- diagnostics and shutdown ---------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        with self._lock:
            active = [t.name for t in self._active]
        values: dict[str, object] = {
            "url": self.url, "channels": len(self._topics), "subscribed": len(active),
            "client_subscriptions": self.listener.subscribes, "max_rate_hz": self._rate}
        for t in self._topics.values():
            if t.forwarded:
                values[f"{t.name} forwarded"] = t.forwarded
        if self.forward_error:
            level, msg = ERROR, f"forwarding stopped: {self.forward_error}"
        else:
            level, msg = OK, (f"serving {len(self._topics)} topics on {self.url}, "
                              f"{len(active)} subscribed")
        self.diag.publish(level, msg, values)

    def on_exit(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)
        for timer in (self._timer, self._diag_timer):
            timer.cancel()
        try:
            self.server.stop()
        except Exception:   # noqa: BLE001  (already stopped)
            pass
        for t in self._topics.values():
            t.channel.close()


def main(args: list[str] | None = None) -> int:
    """Run the bridge until SIGINT/SIGTERM; exit code 2 for a bad parameter or port."""
    return run_node(BridgeNode, args)


if __name__ == "__main__":
    sys.exit(main())

"""Listen to a running graph's /diagnostics and show its status (``run``, ``soak``,
``bench``, ``top``).

:class:`DiagnosticsListener` is a plain rclpy client (its own context, one best-effort
subscription to /diagnostics, spun in a background thread): it works on any ROS 2 graph
whose nodes publish these statuses. :class:`StatusDisplay` refreshes a ``rich`` view 4 times
a second on a terminal, and prints :func:`seatstack.live.status.plain_line` every few
seconds when the stream is not one (CI, a log file).
"""
from __future__ import annotations

import os
import sys
import threading

from seatstack.live.status import GraphStatus, plain_line, render, status_from_msg

__all__ = ["DiagnosticsListener", "StatusDisplay", "LiveStatus"]


class DiagnosticsListener:
    """/diagnostics of the graph on ``env``'s domain into ``status`` (a GraphStatus)."""

    def __init__(self, status: GraphStatus, env: dict[str, str] | None = None) -> None:
        self.status = status
        self.env = env
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def start(self) -> "DiagnosticsListener":
        """Create the context and the node here (in the graph's environment), then spin in
        a background thread."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from seatstack.launch.bringup import graph_environment
        with graph_environment(self.env or {}):
            self._ctx = Context()
            rclpy.init(args=[], context=self._ctx,
                       signal_handler_options=SignalHandlerOptions.NO)
            self._node = rclpy.create_node(f"seatstack_status_{os.getpid()}",
                                           context=self._ctx)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
        self._node.create_subscription(DiagnosticArray, "/diagnostics", self._on_msg, qos)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name="status-listener",
                                        daemon=True)
        self._thread.start()
        return self

    def _on_msg(self, msg) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            for st in msg.status:
                self.status.update(status_from_msg(st), stamp)

    def snapshot(self) -> dict:
        with self._lock:
            return self.status.snapshot()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.2)
            except Exception as exc:  # noqa: BLE001
                if not self._stop.is_set():      # not the context shutting down: say so
                    print(f"WARNING: status display stopped listening: "
                          f"{type(exc).__name__}: {exc}", file=sys.stderr)
                break

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        try:
            self._executor.shutdown(timeout_sec=1.0)
            self._node.destroy_node()
            import rclpy
            rclpy.try_shutdown(context=self._ctx)
        except Exception:  # noqa: BLE001  (already down)
            pass


class StatusDisplay:
    """Show ``source.snapshot()`` on ``stream``: a live ``rich`` view on a terminal, else a
    plain line every ``plain_period_s`` [s] (once something was heard)."""

    def __init__(self, source, stream=None, per_node: bool = False,
                 plain_period_s: float = 5.0) -> None:
        self.source = source
        self.stream = stream or sys.stderr
        self.per_node = per_node
        self.plain_period_s = plain_period_s
        self._live = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> "StatusDisplay":
        if self.stream.isatty():
            from rich.console import Console
            from rich.live import Live
            self._live = Live(get_renderable=lambda: render(self.source.snapshot(),
                                                            self.per_node),
                              console=Console(file=self.stream), refresh_per_second=4,
                              transient=False)
            self._live.start()
        else:
            self._thread = threading.Thread(target=self._plain, name="status-lines",
                                            daemon=True)
            self._thread.start()
        return self

    def _plain(self) -> None:
        while not self._stop.wait(self.plain_period_s):
            self._print_line()

    def _print_line(self) -> None:
        snap = self.source.snapshot()
        if snap["nodes"]:
            print("status: " + plain_line(snap), file=self.stream, flush=True)

    def stop(self) -> None:
        self._stop.set()
        if self._live is not None:
            self._live.stop()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._print_line()                     # the final figures


class LiveStatus:
    """Listener + display, for the commands that drive a graph (``with LiveStatus(...)``).
    Never lets a failure of its own stop the drive: it reports it in one line and goes on
    without a display."""

    def __init__(self, env: dict[str, str] | None, total_s: float | None,
                 speed_kmh: float | None, namespace: str = "") -> None:
        self.status = GraphStatus(total_s, speed_kmh, namespace)
        self.env = env
        self._listener: DiagnosticsListener | None = None
        self._display: StatusDisplay | None = None

    def __enter__(self) -> "LiveStatus":
        try:
            self._listener = DiagnosticsListener(self.status, self.env).start()
            self._display = StatusDisplay(self._listener).start()
        except Exception as exc:  # noqa: BLE001
            print(f"WARNING: no status display: {exc}", file=sys.stderr)
            self.__exit__()
        return self

    def __exit__(self, *_exc) -> None:
        if self._display is not None:
            self._display.stop()
            self._display = None
        if self._listener is not None:
            self._listener.stop()
            self._listener = None

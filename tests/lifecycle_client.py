"""Test helpers for managed nodes: a subscriber that keeps the plant's record
(/seat/applied) and one lifecycle transition through the standard services."""
from __future__ import annotations

import threading
import time

import numpy as np

__all__ = ["AppliedRecord", "transition"]


class AppliedRecord:
    """Every /seat/applied message (the plant's record of each step), received here."""

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("applied_record", context=self.context)
        self.rows: list[tuple[int, int, float]] = []   # (stamp ns, reason, u)
        self._lock = threading.Lock()

        def on(msg) -> None:
            s = msg.header.stamp
            with self._lock:
                self.rows.append((s.sec * 1_000_000_000 + s.nanosec, int(msg.vector.x),
                                  msg.vector.z))

        self.node.create_subscription(Vector3Stamped, "/seat/applied", on,
                                      QoSProfile(depth=5000,
                                                 reliability=ReliabilityPolicy.RELIABLE))
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor(context=self.context)
        self.ex.add_node(self.node)
        self._run = True
        self._t = threading.Thread(target=self._spin, daemon=True)
        self._t.start()

    def _spin(self) -> None:
        while self._run:
            self.ex.spin_once(timeout_sec=0.05)

    def array(self) -> np.ndarray:
        with self._lock:
            return np.array(self.rows, dtype=float).reshape(-1, 3)

    def wait_for(self, pred, timeout_s: float, what: str) -> np.ndarray:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            a = self.array()
            if a.size and pred(a):
                return a
            time.sleep(0.1)
        raise AssertionError(f"{what}: not seen in /seat/applied within {timeout_s} s")

    def close(self) -> None:
        self._run = False
        self._t.join(timeout=2)
        self.ex.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def transition(rec, node: str, verb: str) -> str:
    """``before -> after`` of one lifecycle transition of ``node``, through the standard
    services, from this process (the CLI itself is tried in the test, a few times), with
    the same lost-response handling as the CLI."""
    from seatstack.commands._graph_client import change_state
    ids = {"configure": 1, "cleanup": 2, "activate": 3, "deactivate": 4}
    if verb == "shutdown":
        from seatstack.commands._graph_client import call
        from lifecycle_msgs.srv import GetState
        now = call(rec.svc, GetState, f"/{node}/get_state", GetState.Request(),
                   60.0).current_state.label
        tid = {"unconfigured": 5, "inactive": 6, "active": 7}[now]
    else:
        tid = ids[verb]
    ok, before, after = change_state(rec.svc, f"/{node}", tid, 60.0)
    assert ok, f"{node} refused {verb}: {before} -> {after}"
    return f"{before} -> {after}"

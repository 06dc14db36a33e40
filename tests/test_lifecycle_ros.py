"""Managed nodes end to end, in real processes: the plant and the controller started with
``autostart:=false`` wait unconfigured; ``seatstack lifecycle`` takes them through the
transitions; the plant's own record (/seat/applied) shows u = 0 while it is inactive;
``seatstack param`` reads and sets parameters and a read-only one is refused."""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from conftest import ros_env, wait_line
from seat_common.interfaces import APPLIED_FRESH, APPLIED_INACTIVE, TOPICS

pytestmark = pytest.mark.ros

CLI = [sys.executable, "-m", "seatstack.cli"]


def _cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + list(args), capture_output=True, text=True, env=ros_env(),
                          timeout=timeout_s)


class AppliedRecord:
    """The plant's /seat/applied samples, received in this process: (stamp ns, reason, u)."""

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        rclpy.init(args=[])
        self.node = rclpy.create_node("applied_probe")
        self.rows: list[tuple[int, int, float]] = []
        self._lock = threading.Lock()
        q = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Vector3Stamped, "/" + TOPICS.applied, self._on, q)
        self._run = True
        self._t = threading.Thread(target=self._spin, daemon=True)
        self._t.start()

    def _on(self, m) -> None:
        with self._lock:
            self.rows.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                              int(m.vector.x), m.vector.z))

    def _spin(self) -> None:
        import rclpy
        while self._run and rclpy.ok():
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def mark(self) -> int:
        with self._lock:
            return len(self.rows)

    def since(self, i: int) -> list[tuple[int, int, float]]:
        with self._lock:
            return self.rows[i:]

    def wait_for(self, pred, timeout_s: float, start: int = 0) -> int:
        """Index of the first row from ``start`` on for which pred(row) holds."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            rows = self.since(start)
            for i, r in enumerate(rows):
                if pred(r):
                    return start + i
            time.sleep(0.05)
        raise AssertionError(f"no such /seat/applied sample within {timeout_s} s "
                             f"({len(self.since(start))} since the mark)")

    def close(self) -> None:
        import rclpy
        self._run = False
        self._t.join(timeout=2)
        self.node.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture
def graph(procs):
    road = procs.python("-m", "road_profile.nodes.road_node")
    # lockstep: once both are active the plant waits for every answer, so what it applies
    # is the controller's answer by design, however the machine schedules the processes
    sim = procs.python("-m", "seat_sim.nodes.sim_node", "--ros-args", "-p", "autostart:=false",
                       "-p", "min_subscribers:=0", "-p", "lockstep:=true")
    ctl = procs.python("-m", "seat_control.nodes.controller_node", "--ros-args",
                       "-p", "autostart:=false", "-p", "lockstep:=true")
    for p in (sim, ctl):
        wait_line(p, "waiting for configure", 120)
    rec = AppliedRecord()
    try:
        yield road, sim, ctl, rec
    finally:
        rec.close()


def _state(node: str) -> str:
    r = _cli("lifecycle", node)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().rsplit(": ", 1)[1]


def test_transitions_and_the_plants_record(graph):
    _road, _sim, ctl, rec = graph
    assert _state("seat_sim") == "unconfigured" and _state("lqr_controller") == "unconfigured"
    # an activate is refused while unconfigured, with one line naming the node and state
    r = _cli("lifecycle", "seat_sim", "activate")
    assert r.returncode == 2
    assert r.stderr.strip() == "ERROR: /seat_sim refused activate in state unconfigured " \
                               "(its log says why)"
    assert rec.mark() == 0                                   # nothing steps yet

    # configure both, activate the controller only: the plant steps with u = 0
    for node in ("seat_sim", "lqr_controller"):
        r = _cli("lifecycle", node, "configure")
        assert r.returncode == 0 and r.stdout.strip() == f"/{node}: configure: now inactive"
    assert _cli("lifecycle", "lqr_controller", "activate").returncode == 0
    rec.wait_for(lambda row: True, 60)
    time.sleep(1.0)
    inactive = rec.since(0)
    assert len(inactive) > 100
    assert all(why == APPLIED_INACTIVE and u == 0.0 for _, why, u in inactive), \
        {(why, u) for _, why, u in inactive if why != APPLIED_INACTIVE or u != 0.0}

    # activate the plant: from its first step as active, it applies the controller's
    # answer to each state (lockstep)
    mark = rec.mark()
    r = _cli("lifecycle", "seat_sim", "activate")
    assert r.returncode == 0 and r.stdout.strip() == "/seat_sim: activate: now active"
    first_on = rec.wait_for(lambda row: row[1] != APPLIED_INACTIVE, 60, mark)
    time.sleep(1.0)
    on = rec.since(first_on)
    assert len(on) > 100
    assert all(why == APPLIED_FRESH for _, why, _ in on[:100]), \
        [(i, why, u) for i, (_, why, u) in enumerate(on[:100]) if why != APPLIED_FRESH][:10]
    assert any(u != 0.0 for _, _, u in on[:100])

    # deactivate: from the first inactive step on, every step applies u = 0
    mark = rec.mark()
    assert _cli("lifecycle", "seat_sim", "deactivate").returncode == 0
    first_off = rec.wait_for(lambda row: row[1] == APPLIED_INACTIVE, 60, mark)
    time.sleep(0.5)
    tail = rec.since(first_off)
    assert len(tail) > 100
    assert all(why == APPLIED_INACTIVE and u == 0.0 for _, why, u in tail)
    stamps = [s for s, _, _ in rec.since(0)]
    assert stamps == sorted(stamps)                          # one drive, in order

    # cleanup: the drive ends, the node stays, unconfigured
    r = _cli("lifecycle", "seat_sim", "cleanup")
    assert r.returncode == 0 and r.stdout.strip() == "/seat_sim: cleanup: now unconfigured"
    n = rec.mark()
    time.sleep(1.0)
    assert rec.mark() - n <= 1                               # (the last one in flight)
    assert _state("seat_sim") == "unconfigured"
    assert _state("lqr_controller") == "active"
    assert ctl.poll() is None


def test_param_get_set_and_read_only(graph):
    r = _cli("param", "get", "lqr_controller", "stroke_limit_m")
    assert r.returncode == 0 and r.stdout.strip() == "/lqr_controller stroke_limit_m = 0.05"
    r = _cli("param", "set", "lqr_controller", "stroke_limit_m", "0.02")
    assert r.returncode == 0, r.stderr
    r = _cli("param", "get", "lqr_controller", "stroke_limit_m")
    assert r.stdout.strip() == "/lqr_controller stroke_limit_m = 0.02"
    # a parameter that cannot change at run time is read-only, and says so
    r = _cli("param", "set", "seat_sim", "rate_hz", "500.0")
    assert r.returncode == 2
    line = r.stderr.strip()
    assert line.startswith("ERROR: /seat_sim refused rate_hz = 500.0: ") and "read-only" in line
    assert _cli("param", "get", "seat_sim", "rate_hz").stdout.strip() == \
        "/seat_sim rate_hz = 1000.0"
    # an unknown parameter and a missing node: one line each, exit 2
    r = _cli("param", "get", "seat_sim", "no_such_param")
    assert r.returncode == 2 and "has no parameter 'no_such_param'" in r.stderr
    r = _cli("lifecycle", "no_such_node", "--timeout", "2")
    assert r.returncode == 2
    assert r.stderr.strip().startswith("ERROR: no service /no_such_node/get_state within 2 s")
    names = _cli("param", "list", "seat_sim").stdout.split()
    assert "autostart" in names and "rate_hz" in names

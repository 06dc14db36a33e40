"""``seatstack param`` end to end, in real processes: it reads and sets parameters through
the standard rcl_interfaces services; a parameter that cannot change at run time is
read-only and the node refuses it; a design parameter set on a running controller takes
effect (its /diagnostics report the redesigned gain, checked against the offline design)."""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import ros_env, wait_line

pytestmark = pytest.mark.ros

CLI = [sys.executable, "-m", "seatstack.cli"]


def _cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + list(args), capture_output=True, text=True, env=ros_env(),
                          timeout=timeout_s)


class DiagnosticsProbe:
    """The newest /diagnostics values of one node, received in this process."""

    def __init__(self, node_name: str) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        rclpy.init(args=[])
        self.node = rclpy.create_node("diagnostics_probe")
        self.values: list[dict[str, str]] = []
        self._lock = threading.Lock()
        self._name = node_name

        def on(msg) -> None:
            for st in msg.status:
                if st.name.endswith(self._name):
                    with self._lock:
                        self.values.append({kv.key: kv.value for kv in st.values})

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on, 50)
        self._run = True
        self._t = threading.Thread(target=self._spin, daemon=True)
        self._t.start()

    def _spin(self) -> None:
        import rclpy
        while self._run and rclpy.ok():
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def wait_for(self, pred, timeout_s: float) -> dict[str, str]:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                hit = next((v for v in reversed(self.values) if pred(v)), None)
            if hit is not None:
                return hit
            time.sleep(0.1)
        raise AssertionError(f"no such /diagnostics status of {self._name} within "
                             f"{timeout_s} s ({len(self.values)} received)")

    def close(self) -> None:
        import rclpy
        self._run = False
        self._t.join(timeout=2)
        self.node.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture(scope="module")
def nodes():
    from conftest import ProcessGroup
    procs = ProcessGroup()
    ctl = procs.python("-m", "seat_control.nodes.controller_node")
    # the plant waits for a road and a controller that never come; its parameter services
    # answer meanwhile
    sim = procs.python("-m", "seat_sim.nodes.sim_node", "--ros-args", "-p",
                       "wait_for_graph_s:=600.0")
    wait_line(ctl, "controller lqr: K =", 120)
    wait_line(sim, "plant ready", 120)
    probe = DiagnosticsProbe("lqr_controller")
    try:
        yield ctl, sim, probe
    finally:
        probe.close()
        procs.stop_all()


def test_get_and_set_a_dynamic_parameter(nodes):
    r = _cli("param", "get", "lqr_controller", "stroke_limit_m")
    assert r.returncode == 0 and r.stdout.strip() == "/lqr_controller stroke_limit_m = 0.05"
    r = _cli("param", "set", "lqr_controller", "stroke_limit_m", "0.02")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "/lqr_controller stroke_limit_m = 0.02: set"
    r = _cli("param", "get", "lqr_controller", "stroke_limit_m")
    assert r.stdout.strip() == "/lqr_controller stroke_limit_m = 0.02"


def test_a_design_parameter_takes_effect_on_the_running_controller(nodes):
    from seat_control.controllers import make_controller
    from seat_control.lqr import PAPER_WEIGHTS, BrysonWeights
    from seat_sim.params import TABLE1
    _ctl, _sim, probe = nodes
    before = probe.wait_for(lambda v: "K" in v, 30)
    r = _cli("param", "set", "lqr_controller", "delta", "3.0")
    assert r.returncode == 0, r.stderr
    after = probe.wait_for(lambda v: int(v.get("redesigns", 0)) >= 1, 60)
    want = make_controller("lqr", TABLE1, BrysonWeights(PAPER_WEIGHTS.y_max,
                                                        PAPER_WEIGHTS.alpha, 3.0)).K
    got = np.array([float(x) for x in after["K"].split()])
    np.testing.assert_allclose(got, want, rtol=1e-5)      # diagnostics print 6 digits
    assert after["K"] != before["K"]


def test_a_read_only_parameter_is_refused_in_one_line(nodes):
    r = _cli("param", "set", "seat_sim", "rate_hz", "500.0")
    assert r.returncode == 2
    line = r.stderr.strip()
    assert "\n" not in line
    assert line.startswith("ERROR: /seat_sim refused rate_hz = 500.0: ") and "read-only" in line
    assert _cli("param", "get", "seat_sim", "rate_hz").stdout.strip() == \
        "/seat_sim rate_hz = 1000.0"
    r = _cli("param", "set", "lqr_controller", "state_timeout_s", "0.5")
    assert r.returncode == 2 and "read-only" in r.stderr


def test_bad_requests_get_one_line_and_exit_2(nodes):
    r = _cli("param", "get", "seat_sim", "no_such_param")
    assert r.returncode == 2 and "has no parameter 'no_such_param'" in r.stderr
    r = _cli("param", "get", "no_such_node", "x", "--timeout", "2")
    assert r.returncode == 2
    assert r.stderr.strip().startswith("ERROR: no service /no_such_node/get_parameters "
                                       "within 2 s")
    r = _cli("param", "set", "lqr_controller", "stroke_limit_m", "{a: 1}")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "VALUE" in r.stderr
    r = _cli("param", "get", "not a name", "x")
    assert r.returncode == 2 and "is not a ROS node name" in r.stderr
    names = _cli("param", "list", "seat_sim").stdout.split()
    assert "rate_hz" in names and "command_timeout_s" in names

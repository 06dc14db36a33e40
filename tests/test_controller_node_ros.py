"""The controller node's own logic, on a real rclpy node in this process (isolated domain):
redesigns on parameter changes, the estimator path's gain, malformed states."""
from __future__ import annotations

import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros


@pytest.fixture
def node_factory():
    import rclpy
    rclpy.init(args=["test", "--ros-args", "-p", "estimator:=kalman"])
    made = []

    def make():
        from seat_control.nodes.controller_node import ControllerNode
        n = ControllerNode()
        made.append(n)
        return n
    yield make
    for n in made:
        n.on_exit()
        n.destroy_node()
    rclpy.try_shutdown()


def _wait(pred, timeout_s=60.0):
    t = time.monotonic() + timeout_s
    while time.monotonic() < t:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_a_burst_of_changes_ends_with_the_last_design_and_reaches_the_filter(node_factory):
    from rclpy.parameter import Parameter

    from seat_control.controllers import make_controller
    from seat_control.estimation import gain_on_estimate
    from seat_control.lqr import BrysonWeights, PAPER_WEIGHTS
    node = node_factory()
    assert node.kf is not None
    deltas = [0.5, 2.0, 4.0, 0.25, 3.0]
    for d in deltas:
        r = node.set_parameters([Parameter("delta", value=d)])
        assert r[0].successful
    w = BrysonWeights(PAPER_WEIGHTS.y_max, PAPER_WEIGHTS.alpha, deltas[-1])
    want = make_controller("lqr", weights=w).K
    assert _wait(lambda: np.allclose(node.K, want, rtol=1e-9, atol=0))
    time.sleep(0.5)                        # no older design may land after the newest
    np.testing.assert_allclose(node.K, want, rtol=1e-9, atol=0)
    assert 1 <= node.counters["redesigns"] <= len(deltas)
    # the estimator path feeds back the same gain
    np.testing.assert_allclose(node.kf.K, gain_on_estimate(want, node.kf.n_states),
                               rtol=1e-12, atol=0)


def test_a_malformed_state_does_not_reach_the_filter(node_factory):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    node = node_factory()

    def received(msg):                    # the bytes on the wire, read as the loop reads them
        return node.rt.read(serialize_message(msg))

    bad = JointState()
    bad.header.frame_id = node.frame_id
    bad.position = [0.0]                  # one joint: _kalman_measure would index [1]
    assert not node.rt.usable(received(bad))
    with pytest.raises(IndexError):      # what the loop thread met before the check
        node.rt.measure_state(received(bad))
    other = JointState()
    other.header.frame_id = "another_seat"
    other.position, other.velocity, other.effort = [0.0] * 3, [0.0] * 3, [0.0] * 3
    assert not node.rt.usable(received(other))
    ok = JointState()
    ok.header.frame_id = node.frame_id
    ok.position, ok.velocity, ok.effort = [0.0] * 3, [0.0] * 3, [0.0] * 3
    assert node.rt.usable(received(ok))
    assert node.rt.read(serialize_message(ok)[:20]) is None    # truncated: not a state


def test_read_only_parameters_are_refused_and_dynamic_ones_act(node_factory):
    from rclpy.parameter import Parameter
    node = node_factory()
    r = node.set_parameters([Parameter("state_timeout_s", value=0.5)])
    assert not r[0].successful and "read-only" in r[0].reason
    assert node.cfg["state_timeout_s"] == pytest.approx(0.010)
    r = node.set_parameters([Parameter("stroke_limit_m", value=0.02)])
    assert r[0].successful and node.stroke_limit_m == 0.02
    r = node.set_parameters([Parameter("stroke_taper", value=2.0)])    # out of [0, 1]
    assert not r[0].successful and "stroke_taper" in r[0].reason
    assert node.stroke_taper == pytest.approx(0.8)

"""The plant's bounded catch-up after an overrun, on a real rclpy plant node in this process
(isolated domain): every missed step is integrated and its record published, the samples only
within the budget, the newest always. The budget is decided by the wake-up time passed in, so
what is asserted does not depend on how fast this machine runs."""
from __future__ import annotations

import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros

N_STEPS = 40


@pytest.fixture
def plant():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import Imu, JointState

    from seat_common.interfaces import TOPICS
    rclpy.init(args=["test", "--ros-args", "-p", "accel_noise_std:=0.0"])
    from seat_sim.nodes.sim_node import SimNode
    node = SimNode()
    listener = rclpy.create_node("catch_up_listener")
    got: dict[str, list] = {"applied": [], "state": [], "imu": []}
    q = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    for key, typ, topic in (("applied", Vector3Stamped, TOPICS.applied),
                            ("state", JointState, TOPICS.state), ("imu", Imu, TOPICS.imu)):
        listener.create_subscription(typ, topic, got[key].append, q)
    ex = SingleThreadedExecutor()
    ex.add_node(listener)
    deadline = time.monotonic() + 30
    while node.pub_state.get_subscription_count() < 1 and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    assert node.pub_state.get_subscription_count() >= 1, "the listener was not discovered"
    # a road of its own (a 2 Hz, 2 cm sine), as if the road node had sent it
    k = np.arange(10_000)
    road = node.drive.road
    road.z[:k.size] = 0.02 * np.sin(2 * np.pi * 2.0 * k * node.dt_s)
    road.hi = k.size - 1
    node.drive.stamp0_ns = 1_000_000_000_000
    node.device.start(road.z[0])
    yield node, ex, got
    node.on_exit()
    ex.shutdown()
    listener.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown()


def _collect(ex, got, n_applied, n_state):
    deadline = time.monotonic() + 30
    while (len(got["applied"]) < n_applied or len(got["state"]) < n_state) \
            and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    ex.spin_once(timeout_sec=0.3)          # and nothing more arrives


def _k_of(msg, node) -> int:
    s = msg.header.stamp
    return (s.sec * 1_000_000_000 + s.nanosec - node.drive.stamp0_ns) // node.dt_ns


def _stepped_alone(node, k0, n):
    """The same physics, stepped by a second device: what the plant must have integrated."""
    from seat_sim.device import SeatDevice
    dev = SeatDevice(node.device.params, node.dt_s, node.rules.timeout_steps,
                     accel_noise_std=0.0)
    road = node.drive.road.z
    dev.start(road[0])
    for k in range(k0 + n):
        dev.step(k, road[k])
    return dev.x


def test_past_the_budget_every_step_is_integrated_and_recorded_only_the_newest_sampled(plant):
    node, ex, got = plant
    late = time.monotonic_ns() - 10 * N_STEPS * node.dt_ns   # the budget is spent already
    k = node.drive.catch_up(node, 0, N_STEPS, late)
    assert k == N_STEPS
    _collect(ex, got, N_STEPS, 1)
    # the plant's record of every step, in order
    assert [_k_of(m, node) for m in got["applied"]] == list(range(N_STEPS))
    # one sample: the newest, whose state is what the physics reached after all the steps
    assert [_k_of(m, node) for m in got["state"]] == [N_STEPS]
    assert [_k_of(m, node) for m in got["imu"]] == [N_STEPS]
    x = _stepped_alone(node, 0, N_STEPS)
    s = got["state"][0]
    np.testing.assert_array_equal(list(s.position), x[[0, 2, 4]])
    np.testing.assert_array_equal(list(s.velocity), x[[1, 3, 5]])
    assert x[0] != 0.0                                  # the road moved the seat
    assert node.counters["samples_skipped"] == N_STEPS - 1
    assert node.counters["published"] == 1


def test_within_the_budget_every_sample_goes_out(plant):
    node, ex, got = plant
    early = time.monotonic_ns() + 10**12                # a budget that cannot be spent
    k = node.drive.catch_up(node, 0, N_STEPS, early)
    assert k == N_STEPS
    _collect(ex, got, N_STEPS, N_STEPS)
    assert [_k_of(m, node) for m in got["state"]] == list(range(1, N_STEPS + 1))
    assert [_k_of(m, node) for m in got["applied"]] == list(range(N_STEPS))
    assert node.counters["samples_skipped"] == 0


def test_the_catch_up_stops_at_the_end_of_the_drive(plant):
    node, ex, got = plant
    node.drive.max_steps = 25
    k = node.drive.catch_up(node, 10, N_STEPS, time.monotonic_ns() - 10 * N_STEPS * node.dt_ns)
    assert k == 25
    _collect(ex, got, 15, 1)
    assert [_k_of(m, node) for m in got["applied"]] == list(range(10, 25))
    assert [_k_of(m, node) for m in got["state"]] == [25]  # the drive's last sample

"""Lockstep drives longer than the road node's lead: the road follows the simulated clock.

In lockstep the plant owns /clock and steps as fast as its answers come, faster than real
time on an idle machine. The road node must then publish ahead of the simulated clock, not
of the wall clock: otherwise the plant catches up with the road, waits, and /clock stands
still (docs/architecture.md, "Two clocks"). A drive of a few seconds never gets there (the
road has a head start of the start-up time plus ``lead_s``); these drives do, or would if
the machine let the plant outrun the wall clock, and the road node's own test makes the
simulated clock outrun it by 100 s at once, whatever the machine.

The wall time of a drive is printed (``-s``), not asserted: it is a benchmark figure
(``seatstack bench --lockstep``).
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

from seat_control.comfort import evaluate
from seat_analysis.extract import load_run
from seat_study.engine import Scenario, run_scenario
from seat_analysis.summary import uniform_accel

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
DRIVE_S = 12.0    # longer than the road's lead (1 s) plus any start-up head start


def test_a_long_lockstep_drive_finishes_and_equals_the_offline_engine(tmp_path):
    """12 s with the default controller: every step was taken with a fresh answer and the
    road the road node sent (none late), and the drive is the offline engine's to
    round-off."""
    d = tmp_path / "run"
    t0 = time.monotonic()
    p = subprocess.run([*SEATSTACK, "run", "--quiet", "--no-rt", "--bag", str(d), "--road", "B",
                        "--speed", "100", "--seed", "2", "--duration", str(DRIVE_S),
                        "--lockstep"], capture_output=True, text=True, timeout=1200,
                       env=dict(os.environ))
    wall_s = time.monotonic() - t0
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    run = load_run(d)
    n = int(DRIVE_S * 1000)
    # finished: the plant's own record holds every step, each with the answer to its state
    assert len(run.applied_age) == n and np.all(run.applied_age == 0)
    sim = run.last_diagnostic("seat_sim")["values"]
    assert int(sim["steps"]) == n
    assert int(sim["road_late"]) == 0 and int(sim["lockstep_timeouts"]) == 0
    stepping_s = (int(run.state_publish_ns[-1]) - int(run.state_publish_ns[0])) * 1e-9
    print(f"\n{DRIVE_S:g} s lockstep drive: {wall_s:.1f} s wall in all, {stepping_s:.1f} s "
          f"stepping (real-time factor {DRIVE_S / stepping_s:.2f})")
    ref = run_scenario(Scenario(road_class="B", speed_kmh=100, seed=2, controller="lqr",
                                distance_m=None, duration_s=len(run.state_stamp_ns) / 1000.0))
    scale = np.max(np.abs(ref.trajectory.x), axis=0)
    err = np.max(np.abs(run.x - ref.trajectory.x) / scale)
    assert err <= 1e-9, err
    np.testing.assert_allclose(run.applied_u, ref.trajectory.u[:-1], rtol=0, atol=1e-12)
    a, missing = uniform_accel(run)
    assert missing == 0
    assert evaluate(a, 1000.0).aw_rms == pytest.approx(ref.metrics.aw_rms, rel=1e-9)


def test_the_road_node_on_simulated_time_keeps_ahead_of_the_clock(tmp_path, procs):
    """The road node with use_sim_time, fed /clock by this test as by a plant that steps as
    fast as the road lets it: before any /clock the node has published its lead (a plant
    can start); with /clock always at the sample after the last one received (the plant
    waiting for the road), it publishes the next ones, so the plant is never stuck, and
    100 s of drive go by in far less than the 100 s of the wall clock it took before; its
    samples are those of the offline road."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import JointTrajectory

    from road_profile.synthesis import RoadSpec, SyntheticRoad
    from road_profile.timebase import road_time_series
    from seat_common.cdr import RoadChunkReader
    from seat_common.interfaces import CLOCK_QOS, ROAD_QOS, TOPICS
    from seat_common.node import qos_profile

    lead_s, jump_s = 1.0, 100.0
    params = tmp_path / "road.yaml"
    params.write_text(yaml.safe_dump({"road_profile": {"ros__parameters": {
        "use_sim_time": True, "duration_s": 120.0, "lead_s": lead_s, "seed": 4}}}))
    node_proc = procs.python("-m", "road_profile.nodes.road_node", "--ros-args",
                             "--params-file", str(params))
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = rclpy.create_node("fake_plant", context=ctx)
    reader = RoadChunkReader()
    z = np.full(121_000, np.nan)
    hi = [-1]
    lock = threading.Lock()

    def on_road(data: bytes) -> None:
        t_ns, zs, _has = reader.read(data)
        k = np.rint(t_ns / 1e6).astype(np.int64)
        with lock:
            z[k] = zs
            hi[0] = max(hi[0], int(k[-1]))

    node.create_subscription(JointTrajectory, "/" + TOPICS.road, on_road,
                             qos_profile(ROAD_QOS), raw=True)
    pub = node.create_publisher(Clock, "/clock", qos_profile(CLOCK_QOS))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()

    def wait_for(k: int, limit_s: float, start_ns: int | None = None) -> float:
        """Wall time [s] until sample k arrived; with ``start_ns``, /clock meanwhile at the
        stamp of the sample after the newest received (the drive starting at start_ns)."""
        t0 = time.monotonic()
        msg = Clock()
        while time.monotonic() - t0 < limit_s and node_proc.poll() is None:
            with lock:
                newest = hi[0]
            if newest >= k:
                return time.monotonic() - t0
            if start_ns is not None:
                msg.clock.sec, msg.clock.nanosec = divmod(start_ns + (newest + 1) * 10**6,
                                                          1_000_000_000)
                pub.publish(msg)
            time.sleep(0.05)
        raise AssertionError(f"road sample {k} not published within {limit_s} s (newest "
                             f"{hi[0]}, node rc {node_proc.poll()})")
    try:
        wait_for(int(lead_s * 1000), 60.0)          # before any /clock: its lead
        start_ns = 1_800_000_000 * 10**9            # the drive's start on /clock
        took_s = wait_for(int((jump_s + lead_s) * 1000), jump_s / 2, start_ns)
        print(f"\nroad to {jump_s + lead_s:g} s of simulated time in {took_s:.2f} s of wall "
              "time")
        n = int((jump_s + lead_s) * 1000) + 1
        ref = road_time_series(SyntheticRoad(RoadSpec("B", seed=4)), 100.0, 1e-3, n)
        np.testing.assert_allclose(z[:n], ref, rtol=0, atol=1e-12)
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

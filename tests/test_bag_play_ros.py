"""`seatstack bag play`: a recorded drive played into a fresh comfort monitor gives the same
metrics as the live run (real processes, real DDS, real MCAP)."""
from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from seat_common.bag.reader import BagReader

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]


def _last_float(bag_dir, topic):
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64
    last = None
    for m in BagReader(bag_dir).messages([topic]):
        last = deserialize_message(m.data, Float64).data
    return last


def test_play_into_a_fresh_monitor_reproduces_the_live_metrics(tmp_path, procs):
    run = tmp_path / "run"
    # lockstep: the live monitor weighted every sample (the plant let its reliable readers
    # catch up), so its figure is the whole drive's, whatever the load; and the player lets
    # the fresh monitor catch up too
    p = subprocess.run([*SEATSTACK, "run", "--quiet", "--no-offline", "--bag", str(run),
                        "--duration", "6", "--road", "C", "--speed", "60", "--lockstep", "--no-rt"],
                       capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr
    live = _last_float(run / "graph", "/comfort/aw_rms")
    assert live is not None and live > 0.1
    n_imu = sum(1 for _ in BagReader(run / "graph").messages(["/seat/imu"]))
    mon = procs.python("-m", "seat_control.nodes.comfort_monitor_node", "--ros-args",
                       "-p", f"bag_dir:={tmp_path / 'replayed'}")
    play = subprocess.run([*SEATSTACK, "bag", "play", str(run / "graph"), "--topics",
                           "/seat/imu", "--rate", "2", "--wait-for-subscribers", "30"],
                          capture_output=True, text=True, timeout=180)
    assert play.returncode == 0, play.stderr
    assert f"/seat/imu: {n_imu} messages" in play.stdout
    mon.send_signal(signal.SIGINT)
    assert mon.wait(timeout=20) == 0
    replayed = _last_float(tmp_path / "replayed", "/comfort/aw_rms")
    assert replayed == pytest.approx(live, rel=0.01)


def test_play_refuses_a_missing_topic(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64
    from seat_common.bag.writer import BagWriter
    w = BagWriter(tmp_path / "b")
    w.open()
    w.add_topic("/x", "std_msgs/msg/Float64")
    w.write("/x", serialize_message(Float64(data=1.0)), 1, 1)
    w.close()
    p = subprocess.run([*SEATSTACK, "bag", "play", str(tmp_path / "b"), "--topics", "/nope"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "has no topic '/nope'" in p.stderr

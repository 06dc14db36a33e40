"""An ordinary drive's end, from what one real `seatstack run` recorded (real processes,
rclpy and Fast DDS on the isolated domain of conftest.py):

- the controller learns from the plant's own last status that the drive ended: no ERROR
  about the silence after the last state, but an INFO (level OK) status and log line;
- the comfort monitor's own bag records the QoS its publishers offer, as the graph
  recorder does, and an independent reader (rosbags) reads it.
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
import yaml

from seat_analysis.extract import load_run

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
DRIVE_S = 3.0
#: the controller's status that says the drive ended (seat_control controller_node)
ENDED = f"drive ended: seat_sim finished its {DRIVE_S:g} s drive; output u = 0"
#: the monitor's publishers: interfaces.RECORDED_PUB, written out (reliable, volatile, 1000
#: kept) with rclpy's default durations (0: the middleware's default) as rosbag2 stores it
MONITOR_QOS = {"history": "keep_last", "depth": 1000, "reliability": "reliable",
               "durability": "volatile", "deadline": {"sec": 0, "nsec": 0},
               "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "system_default",
               "liveliness_lease_duration": {"sec": 0, "nsec": 0},
               "avoid_ros_namespace_conventions": False}
MONITOR_TOPICS = {"/comfort/running_rms", "/comfort/aw_rms", "/comfort/mtvv", "/comfort/vdv",
                  "/comfort/crest_factor", "/comfort/aw", "/diagnostics"}


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """One ordinary drive: the B road at 100 km/h with the LQR, in real time."""
    d = tmp_path_factory.mktemp("drive_end") / "run"
    p = subprocess.run([*SEATSTACK, "run", "--quiet", "--bag", str(d), "--road", "B",
                        "--speed", "100", "--duration", str(DRIVE_S)],
                       capture_output=True, text=True, timeout=400, env=dict(os.environ))
    assert p.returncode == 0, p.stdout + p.stderr
    return d


def _statuses(run, node: str) -> list[tuple[int, dict]]:
    return [(t, st) for t, st in run.diagnostics if st["hardware_id"] == f"/{node}"]


def test_the_end_of_the_drive_is_info_not_a_stale_state_error(drive):
    run = load_run(drive)
    plant = _statuses(run, "seat_sim")
    ctl = _statuses(run, "lqr_controller")
    # the plant's own last status: the drive ran to its end
    last = plant[-1][1]["values"]
    assert float(last["sim_time_s"]) == float(last["drive_duration_s"]) == DRIVE_S
    # the controller's word on it: one INFO (OK) status naming the end, in its log too
    ended = [(t, st) for t, st in ctl if st["message"] == ENDED]
    assert ended and all(st["level"] == 0 for _t, st in ended), [st for _t, st in ctl[-5:]]
    log = (drive / "logs" / "lqr_controller.log").read_text(errors="replace")
    assert ENDED in log
    # every state the controller answered came before the end: its count stops there
    n_states = int(ended[-1][1]["values"]["states"])
    assert n_states == max(int(st["values"]["states"]) for _t, st in ctl) > 0
    # no ERROR about a silence after the plant's last step: an ERROR the watchdog raised
    # after the controller's last state would carry that last count (a stall mid-drive,
    # reported later, carries an earlier one), and nothing the controller said after the
    # end is an ERROR
    late = [st for _t, st in ctl if st["level"] == 2 and int(st["values"]["states"]) >= n_states]
    assert late == [], late
    assert all(st["level"] < 2 for t, st in ctl if t >= ended[0][0]), \
        [st for t, st in ctl if t >= ended[0][0]]


def test_comfort_bag_records_the_monitors_publisher_qos(drive):
    meta = yaml.safe_load((drive / "comfort" / "metadata.yaml").read_text())
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
              for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert set(topics) == MONITOR_TOPICS
    for name, profiles in topics.items():
        assert profiles == [MONITOR_QOS], name
    # the same in each MCAP channel's metadata, and rosbags reads it
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability
    from rosbags.rosbag2 import Reader
    with Reader(drive / "comfort") as reader:
        seen = {}
        for c in reader.connections:
            (q,) = c.ext.offered_qos_profiles
            seen[c.topic] = (q.history, q.depth, q.reliability, q.durability)
    assert seen == dict.fromkeys(MONITOR_TOPICS, (QosHistory.KEEP_LAST, 1000,
                                                  QosReliability.RELIABLE,
                                                  QosDurability.VOLATILE))
    from mcap.reader import make_reader

    from seat_common.bag.qos import parse_offered_qos
    files = sorted((drive / "comfort").glob("*.mcap"))
    assert files
    for f in files:
        with open(f, "rb") as fh:
            channels = make_reader(fh).get_summary().channels.values()
        assert {ch.topic for ch in channels} == MONITOR_TOPICS
        for ch in channels:
            prof = parse_offered_qos(ch.metadata["offered_qos_profiles"])
            assert [q.to_dict() for q in prof] == [MONITOR_QOS], ch.topic

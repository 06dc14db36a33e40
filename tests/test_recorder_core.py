"""The recorder's core without ROS: batching into the bag, file rotation, loss counts, the
status and the choice of topics (seat_telemetry.batching, seat_telemetry.discovery).

The bag thread (:class:`BagPump`) writes into a real :class:`BagWriter`; its source is a
plain queue per topic behind the ``take_batch`` seam the node fills from rclpy. Messages
are CDR written by an independent serialiser (rosbags), and the bags are read back by two
independent readers: ``rosbags`` (decoded values) and ``mcap`` (log and publish times,
sequence numbers, per file).
"""
from __future__ import annotations

import collections
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from seat_common.bag import BagWriter, QosProfile
from seat_telemetry.batching import (BagPump, RecorderStats, count_sequence_gaps,
                                     recorder_report, wait_until_quiet)
from seat_telemetry.discovery import (choose_type, message_class, other_publishers,
                                      pending_requests)
from seat_telemetry.errors import TelemetryError
from seat_telemetry.nodes.recorder_params import TopicRequest

T0 = 1_797_000_000_000_000_000   # ns since the epoch
MS = 1_000_000
_TS = get_typestore(Stores.ROS2_JAZZY)
_T = _TS.types
IMU, VEC = "sensor_msgs/msg/Imu", "geometry_msgs/msg/Vector3Stamped"


def _imu(i: int) -> bytes:
    """A sensor_msgs/msg/Imu as CDR, written by rosbags; ``linear_acceleration.z`` = i."""
    v0 = _T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    msg = _T[IMU](
        header=_T["std_msgs/msg/Header"](
            stamp=_T["builtin_interfaces/msg/Time"](sec=(T0 + i * MS) // 10**9,
                                                    nanosec=(T0 + i * MS) % 10**9),
            frame_id="seat_link"),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.zeros(9), angular_velocity=v0,
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=_T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=float(i)),
        linear_acceleration_covariance=np.zeros(9))
    return bytes(_TS.serialize_cdr(msg, IMU))


def _vec(i: int) -> bytes:
    """A geometry_msgs/msg/Vector3Stamped as CDR, written by rosbags; ``vector.x`` = i."""
    msg = _T[VEC](header=_T["std_msgs/msg/Header"](
        stamp=_T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="seat"),
        vector=_T["geometry_msgs/msg/Vector3"](x=float(i), y=0.0, z=0.0))
    return bytes(_TS.serialize_cdr(msg, VEC))


class Queue:
    """One topic's reader queue: what its publishers sent, not yet taken."""

    def __init__(self) -> None:
        self.items: collections.deque = collections.deque()
        self.lock = threading.Lock()
        self.takes = 0

    def put(self, data: bytes, recv_ns: int, src_ns: int, seq: int) -> None:
        with self.lock:
            self.items.append((data, recv_ns, src_ns, seq))


def take_batch(q: Queue, limit: int, datas, recv, src, seqs) -> int:
    """The ``take_batch`` seam on a :class:`Queue`."""
    n = 0
    with q.lock:
        q.takes += 1
        while n < limit and q.items:
            d, r, s, k = q.items.popleft()
            datas.append(d); recv.append(r); src.append(s); seqs.append(k)
            n += 1
    return n


def _per_file(bag_dir: Path) -> list[list[tuple[str, int, int, int]]]:
    """Per file in metadata.yaml order: (topic, log time, publish time, sequence) of each
    message, read by mcap's reader."""
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    out = []
    for rel in info["relative_file_paths"]:
        with open(bag_dir / rel, "rb") as fh:
            out.append([(ch.topic, m.log_time, m.publish_time, m.sequence)
                        for _, ch, m in make_reader(fh).iter_messages(log_time_order=False)])
    assert sum(map(len, out)) == info["message_count"]
    return out


def _decoded(bag_dir: Path) -> dict[str, list[float]]:
    """Per topic, the value each message carries, in log-time order, read by rosbags."""
    got: dict[str, list[float]] = collections.defaultdict(list)
    with AnyReader([bag_dir]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            got[conn.topic].append(msg.linear_acceleration.z if conn.msgtype == IMU
                                   else msg.vector.x)
    return got


@pytest.mark.parametrize("split", [{}, {"max_bag_duration_s": 1.0},
                                   {"max_bag_size_bytes": 60_000, "chunk_size_bytes": 8192}])
def test_every_message_reaches_the_bag_across_the_file_rotation(tmp_path, split):
    """3.5 s of a 1 kHz and a 100 Hz topic, the second added while the first flows; the
    publisher delivers in bursts while the bag thread runs."""
    bag_dir = tmp_path / "drive"
    bag = BagWriter(bag_dir, chunk_duration_s=0.25, **split).open()
    pump = BagPump(bag, take_batch, period_s=0.002, drain_limit=150)
    qi, qv = Queue(), Queue()
    assert pump.add_topic("/seat/imu", IMU, (QosProfile(reliability="best_effort"),),
                          "not a hash", qi) == 0
    assert pump.registrations[0].type_hash == ""          # a non-RIHS01 hash is dropped
    pump.start()
    n = 3500
    sent: dict[str, list] = {"/seat/imu": [], "/seat/vec": []}
    for i in range(n):
        recv = T0 + i * MS
        qi.put(_imu(i), recv, recv - 20_000, i + 1)
        sent["/seat/imu"].append((recv, recv - 20_000, i + 1))
        if i == 1200:
            assert pump.add_topic("/seat/vec", VEC, (QosProfile(),), "", qv) == 1
        if i > 1200 and i % 10 == 0:
            # log times of the second topic lag by up to 30 ms (taken after the first)
            recv_v = T0 + (i - 30) * MS
            qv.put(_vec(i), recv_v, recv_v, i // 10)
            sent["/seat/vec"].append((recv_v, recv_v, i // 10))
        if i % 400 == 0:
            time.sleep(0.005)
    pump.finish()
    assert not pump.failed.is_set() and pump.stats.error == ""
    assert not bag.is_open and not qi.items and not qv.items

    files = _per_file(bag_dir)
    by_topic: dict[str, list] = collections.defaultdict(list)
    for msgs in files:
        for topic, log, pub, seq in msgs:
            by_topic[topic].append((log, pub, seq))
    assert by_topic == sent                          # each message once, in order, its times
    got = _decoded(bag_dir)
    assert got["/seat/imu"] == [float(i) for i in range(n)]
    assert got["/seat/vec"] == [float(i) for i in range(1210, n, 10)]

    st = pump.stats
    assert st.written == [n, len(sent["/seat/vec"])] == st.on_disk
    assert st.gaps == [0, 0]
    assert pump.received == n + len(sent["/seat/vec"])
    assert st.payload_bytes == sum(map(len, (_imu(i) for i in range(n)))) + sum(
        map(len, (_vec(i) for i in range(1210, n, 10))))
    spans = [max(m[1] for m in f) - min(m[1] for m in f) for f in files]
    if "max_bag_duration_s" in split:
        # 3.5 s in files of at most 1 s of log time (more files when the drain limit lets
        # one topic's log times run ahead of the other's)
        assert len(files) >= 4 and max(spans) <= 1_000_000_000
    elif "max_bag_size_bytes" in split:
        assert len(files) >= 4
        sizes = [(bag_dir / p).stat().st_size for p in
                 yaml.safe_load((bag_dir / "metadata.yaml").read_text())
                 ["rosbag2_bagfile_information"]["relative_file_paths"]]
        assert max(sizes[:-1]) <= 60_000 + 16_384   # the limit, one chunk and the summary
    else:
        assert len(files) == 1


def test_finish_takes_everything_still_queued_whatever_the_drain_limit(tmp_path):
    bag = BagWriter(tmp_path / "b").open()
    pump = BagPump(bag, take_batch, period_s=10.0, drain_limit=7)   # one round, then waits
    q = Queue()
    pump.add_topic("/seat/imu", IMU, (QosProfile(),), "", q)
    pump.start()
    for i in range(100):
        q.put(_imu(i), T0 + i * MS, 0, 0)                # no source time, no sequence
    pump.finish()
    assert not pump.is_alive() and not bag.is_open
    assert pump.stats.written == [100] and pump.stats.gaps == [0]
    assert q.takes >= 100 // 7
    (msgs,) = _per_file(tmp_path / "b")
    # a publish time of 0 is stored as the log time, as rosbag2 does
    assert [(log, pub) for _, log, pub, _ in msgs] == [(T0 + i * MS,) * 2 for i in range(100)]


def test_a_missing_receive_time_is_the_clock_of_the_take(tmp_path):
    bag = BagWriter(tmp_path / "b").open()
    pump = BagPump(bag, take_batch, clock_ns=lambda: T0 + 777)
    q = Queue()
    pump.add_topic("/seat/imu", IMU, (QosProfile(),), "", q)
    for i in range(3):
        q.put(_imu(i), 0 if i != 1 else T0 + 5, T0 + 1, i + 1)
    pump.start()
    pump.finish()
    (msgs,) = _per_file(tmp_path / "b")
    assert [m[1] for m in msgs] == [T0 + 777, T0 + 5, T0 + 777]


def test_lost_messages_count_only_for_a_single_publisher(tmp_path):
    bag = BagWriter(tmp_path / "b").open()
    pump = BagPump(bag, take_batch, period_s=0.001)
    one, two = Queue(), Queue()
    pump.add_topic("/one", IMU, (QosProfile(),), "", one)
    pump.add_topic("/two", IMU, (QosProfile(), QosProfile()), "", two)   # two publishers
    assert pump.single_publisher == [True, False]
    # /one: 1..10, 14..20 (3 lost), a restart at 1..5 (none lost), then 9 (3 lost)
    seqs_one = list(range(1, 11)) + list(range(14, 21)) + list(range(1, 6)) + [9]
    # /two: two publishers interleave their own numbers: gaps in the merge are no loss
    seqs_two = [1, 1, 2, 2, 3, 5, 4, 9]
    for k, s in enumerate(seqs_one):
        one.put(_imu(k), T0 + k * MS, 0, s)
    for k, s in enumerate(seqs_two):
        two.put(_imu(k), T0 + k * MS, 0, s)
    pump.start()
    pump.finish()
    assert pump.stats.written == [len(seqs_one), len(seqs_two)]
    assert pump.stats.gaps == [6, 0]
    r = recorder_report(pump.stats, ["/one", "/two"], topics_pending=0, files=1)
    assert (r.level, r.message) == ("WARN", "6 messages dropped")
    assert r.values["/one drops"] == 6 and r.values["drops"] == 6


def test_a_failed_take_stops_the_thread_and_closes_a_readable_bag(tmp_path):
    bag = BagWriter(tmp_path / "b").open()
    calls = []

    def flaky(q, limit, datas, recv, src, seqs):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("take failed")
        return take_batch(q, limit, datas, recv, src, seqs)

    q = Queue()
    for i in range(5):
        q.put(_imu(i), T0 + i * MS, 0, i + 1)
    pump = BagPump(bag, flaky, period_s=0.001)
    pump.add_topic("/seat/imu", IMU, (QosProfile(),), "", q)
    pump.start()
    assert pump.failed.wait(5.0)
    pump.finish()
    assert pump.stats.error == "RuntimeError: take failed"
    assert not bag.is_open
    assert _decoded(tmp_path / "b")["/seat/imu"] == [0.0, 1.0, 2.0, 3.0, 4.0]
    r = recorder_report(pump.stats, ["/seat/imu"], topics_pending=0, files=1)
    assert (r.level, r.message) == ("ERROR", "write failed: RuntimeError: take failed")


@pytest.mark.parametrize("last,seqs,want", [
    (0, [1, 2, 3], (0, 3)), (3, [4, 5, 6], (0, 6)),        # consecutive
    (3, [5, 6, 9], (3, 9)),                                 # 4, 7 and 8 lost
    (0, [4, 5], (0, 5)),                                    # nothing seen before: no loss
    (9, [1, 2, 4], (1, 4)),                                 # a restart, then 3 lost
    (2, [0, 0, 4, 0], (1, 4)),                              # 0: unknown, skipped
    (7, [], (0, 7)),
])
def test_sequence_gaps(last, seqs, want):
    assert count_sequence_gaps(last, seqs) == want


def test_the_report_of_a_healthy_recording():
    st = RecorderStats(written=[10, 4], on_disk=[8], gaps=[0, 0], payload_bytes=999)
    r = recorder_report(st, ["/a", "/b", "/pending"], topics_pending=1, files=2)
    assert (r.level, r.message) == ("OK", "recording 2 topics")
    assert r.values == {"messages_written": 14, "bytes_written": 999, "drops": 0,
                        "topics_pending": 1, "files": 2, "/a messages": 10, "/a on disk": 8,
                        "/a drops": 0, "/b messages": 4, "/b on disk": 0, "/b drops": 0}


class FakeClock:
    """A monotonic clock that advances only when slept on."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


def test_waiting_until_quiet():
    clock = FakeClock()
    # messages keep coming for 1 s, then stop: quiet 0.2 s later
    got = wait_until_quiet(lambda: int(min(clock.t, 101.0) * 1000), lambda: False,
                           quiet_s=0.2, limit_s=3.0, poll_s=0.01, clock=clock,
                           sleep=clock.sleep)
    assert got and clock.t == pytest.approx(101.2, abs=0.02)
    clock = FakeClock()
    assert not wait_until_quiet(lambda: int(clock.t * 1000), lambda: False, limit_s=3.0,
                                clock=clock, sleep=clock.sleep)          # never quiet
    assert clock.t == pytest.approx(103.0, abs=0.03)
    clock = FakeClock()
    assert not wait_until_quiet(lambda: 0, lambda: True, clock=clock, sleep=clock.sleep)
    assert clock.t == 100.0                                              # failed: no wait


def test_which_topics_are_still_to_subscribe():
    req = [TopicRequest("/seat/imu"), TopicRequest("/seat/state", "sensor_msgs/msg/JointState")]
    assert pending_requests(req, ["/seat/imu"], ["/x"]) == [req[1]]
    assert pending_requests(req, ["/seat/imu", "/seat/state"], []) == []
    graph = ["/seat/imu", "/a", "/_hidden", "/ns/_private/x", "/b_c"]
    assert pending_requests([], ["/a"], graph) == [TopicRequest("/seat/imu"),
                                                    TopicRequest("/b_c")]


def test_the_type_to_record():
    assert choose_type(None, [IMU, IMU]) == (IMU, "")
    assert choose_type(IMU, [IMU, VEC]) == (IMU, "")
    assert choose_type(None, [VEC, IMU]) == (
        None, f"publishers offer {VEC}, {IMU}, expected one type")
    assert choose_type(IMU, [VEC]) == (None, f"publishers offer {VEC}, expected {IMU}")


def test_its_own_publishers_aside():
    infos = [SimpleNamespace(node_name="recorder", node_namespace="/"),
             SimpleNamespace(node_name="recorder", node_namespace="/car2"),
             SimpleNamespace(node_name="sim", node_namespace="/")]
    assert other_publishers(infos, "recorder", "/") == infos[1:]


def test_the_message_class_of_a_type():
    cls = message_class("sensor_msgs/Imu")
    assert (cls.__module__.split(".")[0], cls.__name__) == ("sensor_msgs", "Imu")
    with pytest.raises(TelemetryError, match="install the no_such_msgs package"):
        message_class("no_such_msgs/msg/Thing")

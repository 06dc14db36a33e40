"""The batch paths of the ancillary nodes equal what they replace (no ROS graph needed).

* road: :class:`ChunkEncoder` bytes deserialise to the chunks the node used to build point by
  point from road_time_series, and equal rmw_fastrtps's own wire bytes of them;
* monitor: :class:`ImuBatchDecoder` equals ``deserialize_message``, and
  :func:`check_imu_batch` equals the sample-by-sample checks (counts and accepted samples);
* the CPU sampler reads /proc like ``time.process_time``.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from road_profile.nodes.road_node import ChunkEncoder  # noqa: E402
from road_profile.synthesis import RoadSpec, SyntheticRoad  # noqa: E402
from road_profile.timebase import road_time_series  # noqa: E402
from seat_control.comfort.monitor import ImuBatchDecoder, check_imu_batch  # noqa: E402

DT_NS = 1_000_000


def _old_chunk(road, speed_kmh, k0, n, dt_ns=DT_NS):
    """The chunk as the road node built it before (one message object per point)."""
    z = road_time_series(road, speed_kmh, dt_ns * 1e-9, n, start_index=k0)
    msg = JointTrajectory()
    msg.joint_names = ["road"]
    pts = []
    for i in range(n):
        t = (k0 + i) * dt_ns
        pts.append(JointTrajectoryPoint(
            positions=[float(z[i])],
            time_from_start=Duration(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)))
    msg.points = pts
    return msg


@pytest.mark.parametrize("k0,n,chunk", [(0, 10, 10), (0, 2003, 10), (987_654, 1000, 10),
                                        (3_599_990, 25, 7), (5, 1, 1)])
def test_road_chunks_equal_the_point_by_point_messages(k0, n, chunk):
    road = SyntheticRoad(RoadSpec("B", seed=3))
    z = road_time_series(road, 100.0, 1e-3, n, start_index=k0)
    chunks = ChunkEncoder(DT_NS).encode(z, k0, chunk)
    assert len(chunks) == math.ceil(n / chunk)
    for j, raw in enumerate(chunks):
        m = min(chunk, n - j * chunk)
        old = _old_chunk(road, 100.0, k0 + j * chunk, m)
        got = deserialize_message(raw, JointTrajectory)
        assert got == old
        # bit-identical samples (the plant and the tests compare with road_time_series)
        assert [p.positions[0] for p in got.points] == z[j * chunk:j * chunk + m].tolist()
        # the exact CDR length of the message (rclpy's serialize_message pads its buffer)
        assert len(raw) == 40 + 32 * m


def test_road_chunk_bytes_are_the_wire_bytes():
    """rmw_fastrtps puts the message's exact CDR length on the wire with zero padding: the
    prefix of serialize_message's (over-allocated) buffer, padding bytes aside."""
    raw, pos, sec = ChunkEncoder.template(3)
    msg = JointTrajectory(joint_names=["road"], points=[
        JointTrajectoryPoint(positions=[0.0], time_from_start=Duration()) for _ in range(3)])
    ref = serialize_message(msg)[:len(raw)]
    pad = {17, 18, 19, 33, 34, 35}          # after the two strings: uninitialised in rclpy
    assert all(a == b for i, (a, b) in enumerate(zip(raw, ref)) if i not in pad)
    assert len(raw) == 40 + 32 * 3
    assert pos == [44, 76, 108] and sec == [64, 96, 128]


def _imu(stamp_ns: int, az: float, frame: str = "seat_link") -> bytes:
    m = Imu()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.linear_acceleration.z = az
    m.orientation_covariance[0] = -1.0
    return serialize_message(m)


def test_imu_batch_decoder_equals_deserialize():
    rng = np.random.default_rng(1)
    frames = ["seat_link", "not_the_seat", "", "x" * 37]
    datas, want = [], []
    t0 = 1_797_000_000_123_456_789
    for i in range(500):
        f = frames[rng.integers(0, len(frames))] if i % 7 == 0 else "seat_link"
        az = float(rng.normal(9.8, 1.0)) if i % 11 else math.nan
        datas.append(_imu(t0 + i * DT_NS, az, f))
        want.append((t0 + i * DT_NS, az, f))
    datas.insert(3, b"\x00\x01\x00")         # too short: undecodable
    want.insert(3, (0, math.nan, None))
    dec = ImuBatchDecoder()                   # layouts carried across batches
    t, a, fr = dec.decode(datas[:250])
    t2, a2, fr2 = dec.decode(datas[250:])
    t, a, fr = np.r_[t, t2], np.r_[a, a2], np.r_[fr, fr2]
    for i, (ws, wa, wf) in enumerate(want):
        assert fr[i] == wf
        if wf is not None:
            ref = deserialize_message(datas[i], Imu)
            assert t[i] == ref.header.stamp.sec * 1_000_000_000 + ref.header.stamp.nanosec == ws
            assert (a[i] == wa) or (math.isnan(a[i]) and math.isnan(wa))


def _sequential(stamps, accs, frames, frame_id, last, limit, dt_ns):
    """The monitor's checks as they were: one sample after the other."""
    c = dict(dropped_malformed=0, dropped_nonfinite=0, dropped_frame=0,
             dropped_backwards=0, dropped_future=0, gaps=0)
    keep = []
    for i, (t, a, f) in enumerate(zip(stamps, accs, frames)):
        if f is None:
            c["dropped_malformed"] += 1
            continue
        if not math.isfinite(a):
            c["dropped_nonfinite"] += 1
            continue
        if frame_id and f != frame_id:
            c["dropped_frame"] += 1
            continue
        if t <= last:
            c["dropped_backwards"] += 1
            continue
        if t > limit:
            c["dropped_future"] += 1
            continue
        if last >= 0 and t - last > 1.5 * dt_ns:
            c["gaps"] += 1
        last = t
        keep.append(i)
    return keep, c, last


@pytest.mark.parametrize("seed", range(12))
def test_imu_batch_checks_equal_the_sample_by_sample_checks(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    now = 1_797_000_000_000_000_000
    t = now - 2_000_000_000 + np.arange(n, dtype=np.int64) * DT_NS
    kind = rng.choice(["ok", "nan", "frame", "future", "back", "gap", "dup", "bad"], size=n,
                      p=[0.6, 0.05, 0.05, 0.05, 0.08, 0.05, 0.07, 0.05])
    a = rng.normal(9.8, 0.5, n)
    frame = np.array(["seat_link"] * n, dtype=object)
    for i, k in enumerate(kind):
        if k == "nan":
            a[i] = [math.nan, math.inf, -math.inf][i % 3]
        elif k == "frame":
            frame[i] = "not_the_seat"
        elif k == "future":
            t[i] = now + 100 * 10**9
        elif k == "back":
            t[i] -= 5 * 10**9
        elif k == "gap":
            t[i:] += 7 * DT_NS
        elif k == "dup" and i:
            t[i] = t[i - 1]
        elif k == "bad":
            frame[i], a[i] = None, math.nan
    limit = now + 1e9
    for fid in ("seat_link", ""):
        for last in (-1, int(t[0]) - DT_NS, int(t[n // 2])):
            want_keep, want_c, want_last = _sequential(t.tolist(), a.tolist(), frame.tolist(),
                                                       fid, last, limit, DT_NS)
            keep, c, new_last = check_imu_batch(t, a, frame, frame_id=fid, last_stamp_ns=last,
                                                future_limit_ns=limit, dt_ns=DT_NS)
            assert keep.tolist() == want_keep
            assert c == want_c
            assert new_last == want_last


def test_imu_batch_checks_of_an_empty_or_all_bad_batch():
    e = np.zeros(0, dtype=np.int64)
    keep, c, last = check_imu_batch(e, np.zeros(0), np.zeros(0, dtype=object),
                                    frame_id="seat_link", last_stamp_ns=5,
                                    future_limit_ns=1e18, dt_ns=DT_NS)
    assert keep.size == 0 and last == 5 and not any(c.values())
    keep, c, last = check_imu_batch(np.array([3, 4]), np.array([math.nan, 1.0]),
                                    np.array(["seat_link", "other"], dtype=object),
                                    frame_id="seat_link", last_stamp_ns=-1,
                                    future_limit_ns=1e18, dt_ns=DT_NS)
    assert keep.size == 0 and last == -1
    assert c["dropped_nonfinite"] == 1 and c["dropped_frame"] == 1


def test_cpu_sampler_reads_proc_like_process_time():
    from seatstack.launch.cpu import CpuSampler, cpu_percent, cpu_seconds
    c0, p0 = cpu_seconds(os.getpid()), time.process_time()
    x = 0
    t_end = time.process_time() + 0.3
    while time.process_time() < t_end:
        x += 1
    c1, p1 = cpu_seconds(os.getpid()), time.process_time()
    assert c1 - c0 == pytest.approx(p1 - p0, abs=0.05)
    s = CpuSampler({"me": os.getpid(), "gone": 2**22 + 12345})
    a = s.mark()
    assert a.cpu_s["gone"] is None
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:
        x += 1
    pct = s.percent(a)
    assert pct["gone"] is None and 0 <= pct["me"] <= 100 * (os.cpu_count() or 1) + 5
    idle = cpu_percent({"me": os.getpid()}, 0.2)
    assert idle["me"] < 50


@pytest.mark.parametrize("split_s,chunk_bytes", [(0.0, 1 << 20), (0.0, 3000), (0.05, 4096)])
def test_bag_write_many_equals_write_one_by_one(tmp_path, split_s, chunk_bytes):
    """The batch path (and its seam onto mcap internals, ``append_messages``) writes the same
    files, byte for byte, as ``write`` message by message; chunks cut by size and by data
    time inside a batch, and splits, included."""
    import hashlib

    from seat_common.bag import BagWriter
    from seat_common.bag.writer import _batch_seam_ok
    rng = np.random.default_rng(3)
    t0 = 1_797_000_000_000_000_000
    batches = []
    for b in range(60):
        topic = b % 3
        n = int(rng.integers(1, 40))
        log = [t0 + (b * 40 + i) * 700_000 for i in range(n)]
        pub = [0 if i % 5 == 0 else t - 150_000 for i, t in enumerate(log)]
        batches.append((topic, [bytes(rng.integers(0, 256, int(rng.integers(20, 90)),
                                                   dtype=np.uint8)) for _ in range(n)],
                        log, pub, [b * 40 + i + 1 for i in range(n)]))
    digests = {}
    for how in ("one", "many", "many_fallback"):
        (tmp_path / how).mkdir()
        w = BagWriter(tmp_path / how / "bag", fsync=False, max_bag_duration_s=split_s,
                      chunk_duration_s=0.01, chunk_size_bytes=chunk_bytes)
        w.open()
        ids = [w.add_topic(f"/t{i}", "sensor_msgs/msg/Imu") for i in range(3)]
        if how == "many":
            assert _batch_seam_ok(w._file)     # mcap changed: update append_messages
        if how == "many_fallback":
            w._file._batch_seam_ok = False
        for topic, datas, log, pub, seq in batches:
            if how == "one":
                for d, lt, pt, sq in zip(datas, log, pub, seq):
                    w.write(ids[topic], d, lt, pt or lt, sq)
            else:
                w.write_many(ids[topic], datas, log, pub, seq)
        summary = w.close()
        h = hashlib.sha1()
        for f in sorted((tmp_path / how / "bag").iterdir()):
            h.update(f.name.encode() + f.read_bytes())
        digests[how] = (h.hexdigest(), summary.message_count, len(summary.files))
    assert digests["many"] == digests["one"] == digests["many_fallback"]
    assert digests["one"][1] == sum(len(b[1]) for b in batches)
    assert (digests["one"][2] > 1) == (split_s > 0)


@pytest.mark.parametrize("batched", [True, False])
def test_a_chunk_spans_less_than_chunk_duration_when_batches_go_back_in_time(tmp_path,
                                                                             batched):
    """The recorder writes one topic's batch after another's, so log times go back in time
    at each topic change: still every chunk spans less than chunk_duration of log time (what
    a SIGKILL loses with the open chunk is less than that on every topic). Read back with
    mcap's own reader."""
    from mcap.reader import make_reader

    from seat_common.bag import BagWriter
    t0 = 1_797_000_000_000_000_000
    w = BagWriter(tmp_path / "bag", fsync=False, chunk_duration_s=0.3)
    w.open()
    ids = [w.add_topic(f"/t{i}", "std_msgs/msg/Float64") for i in range(2)]
    data = [bytes(12)] * 500
    for rnd in range(3):                      # 3 rounds of 0.5 s of both topics, 1 kHz
        log = [t0 + (rnd * 500 + i) * 1_000_000 for i in range(500)]
        for tid in ids:
            if batched:
                w.write_many(tid, data, log, log, list(range(1, 501)))
            else:
                for d, t in zip(data, log):
                    w.write(tid, d, t, t)
    w.close()
    spans = []
    for f in sorted((tmp_path / "bag").glob("*.mcap")):
        with open(f, "rb") as fh:
            summary = make_reader(fh).get_summary()
            spans += [c.message_end_time - c.message_start_time for c in summary.chunk_indexes]
    assert len(spans) >= 5 and max(spans) < 300_000_000, spans

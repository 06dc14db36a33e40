"""The 1 kHz path's own CDR: templates that the plant and the controller publish, and the raw
readers of /road/profile and /seat/state, checked against rclpy's serialiser and
deserialiser (an independent implementation: rosidl's C typesupport and Fast CDR)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from seat_common.cdr import CdrError, JointStateReader, RoadChunkReader
from seat_common.cdrtemplate import CdrTemplate
from seat_common.interfaces import STATE_JOINTS
from seat_common.messages import (TYRE_FRAME, imu_message, imu_template, state_template,
                                  tyre_template, vector_template)

RNG = np.random.default_rng(7)


def _stamp(m, sec, nsec):
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec


def _values(n):
    v = RNG.normal(size=n) * 10.0 ** RNG.integers(-6, 4, size=n)
    if n > 2:
        v[0] = -0.0          # the sign bit survives
    return [float(x) for x in v]


def _same_cdr(ours: bytes, ref: bytes, type_name: str) -> None:
    """``ours`` equals rclpy's ``ref`` byte for byte, but for the alignment padding: CDR
    leaves it unspecified, and rclpy's serialiser does not clear it (seen: 0x55 there)."""
    from seat_common.cdr import Walker, FAST_TYPES
    assert len(ours) == len(ref)
    w = Walker(bytes(ours))
    FAST_TYPES[type_name](w)
    pad = set(w.padding)
    diff = [i for i in range(len(ours)) if ours[i] != ref[i]]
    assert all(i in pad for i in diff), [(i, ours[i], ref[i]) for i in diff if i not in pad]


@pytest.mark.parametrize("trial", range(20))
def test_state_template_equals_rclpy_serialisation(trial):
    frame = ["seat_link", "s", "a_much_longer_frame_name_x"][trial % 3]
    tpl = state_template(frame)
    sec, nsec = int(RNG.integers(0, 2**31 - 1)), int(RNG.integers(0, 10**9))
    v = _values(9)
    ref = JointState(name=list(STATE_JOINTS), position=v[0:3], velocity=v[3:6],
                     effort=v[6:9])
    ref.header.frame_id = frame
    _stamp(ref, sec, nsec)
    data = tpl.encode(sec, nsec, *v)
    _same_cdr(data, serialize_message(ref), "sensor_msgs/msg/JointState")
    back = deserialize_message(data, JointState)
    assert list(back.position) == v[0:3] and list(back.velocity) == v[3:6]
    assert list(back.effort) == v[6:9] and back.header.frame_id == frame


@pytest.mark.parametrize("trial", range(10))
def test_imu_vector_and_tyre_templates_equal_rclpy(trial):
    sec, nsec = int(RNG.integers(0, 2**31 - 1)), int(RNG.integers(0, 10**9))
    a, x, y, z, f = _values(5)
    std = float(RNG.uniform(0, 0.5))
    imu = imu_message("seat_link", std)
    imu.linear_acceleration.z = a
    _stamp(imu, sec, nsec)
    _same_cdr(imu_template("seat_link", std).encode(sec, nsec, a), serialize_message(imu),
              "sensor_msgs/msg/Imu")
    v = Vector3Stamped()
    v.header.frame_id = "bus_body"
    v.vector.x, v.vector.y, v.vector.z = x, y, z
    _stamp(v, sec, nsec)
    _same_cdr(vector_template("bus_body").encode(sec, nsec, x, y, z), serialize_message(v),
              "geometry_msgs/msg/Vector3Stamped")
    w = WrenchStamped()
    w.header.frame_id = TYRE_FRAME
    w.wrench.force.z = f
    _stamp(w, sec, nsec)
    _same_cdr(tyre_template().encode(sec, nsec, f), serialize_message(w),
              "geometry_msgs/msg/WrenchStamped")
    back = deserialize_message(tyre_template().encode(sec, nsec, f), WrenchStamped)
    assert back.wrench.force.z == f and back.header.stamp.nanosec == nsec


def test_template_keeps_non_finite_values():
    tpl = vector_template("seat_link")
    back = deserialize_message(tpl.encode(1, 2, math.nan, math.inf, -math.inf), Vector3Stamped)
    assert math.isnan(back.vector.x) and back.vector.y == math.inf
    assert back.vector.z == -math.inf


def test_template_refuses_a_field_it_cannot_find():
    with pytest.raises(AttributeError):
        CdrTemplate(Imu(), ["linear_acceleration.w"])


def _trajectory(points, names=("road",), frame=""):
    m = JointTrajectory()
    m.header.frame_id = frame
    m.joint_names = list(names)
    m.points = [JointTrajectoryPoint(positions=p, velocities=v, accelerations=a,
                                     time_from_start=Duration(sec=s, nanosec=ns))
                for p, v, a, s, ns in points]
    return m


@pytest.mark.parametrize("trial", range(15))
def test_road_reader_equals_rclpy_for_any_chunk(trial):
    n = int(RNG.integers(0, 40))
    pts = []
    for _ in range(n):
        npos = int(RNG.choice([0, 1, 1, 1, 3]))
        pts.append((_values(npos) if npos else [], _values(int(RNG.integers(0, 3)))
                    if RNG.random() < 0.3 else [], [0.5] if RNG.random() < 0.1 else [],
                    int(RNG.integers(0, 10**6)), int(RNG.integers(0, 10**9))))
    names = ["road"] if trial % 2 else ["road", "left_wheel"]
    msg = _trajectory(pts, names, frame="map" if trial % 3 == 0 else "")
    data = serialize_message(msg)
    t, z, has = RoadChunkReader().read(data)
    ref = deserialize_message(data, JointTrajectory)
    assert t.tolist() == [p.time_from_start.sec * 10**9 + p.time_from_start.nanosec
                          for p in ref.points]
    assert has.tolist() == [len(p.positions) > 0 for p in ref.points]
    assert z[has].tolist() == [p.positions[0] for p in ref.points if len(p.positions)]
    assert np.isnan(z[~has]).all()


def test_road_reader_cache_does_not_confuse_layouts_of_equal_size():
    reader = RoadChunkReader()
    a = serialize_message(_trajectory([([1.0], [], [], 1, 0), ([], [2.0], [], 2, 0)]))
    b = serialize_message(_trajectory([([], [3.0], [], 1, 0), ([4.0], [], [], 2, 0)]))
    assert len(a) == len(b)
    ta, za, ha = reader.read(a)
    tb, zb, hb = reader.read(b)
    assert ha.tolist() == [True, False] and za[0] == 1.0
    assert hb.tolist() == [False, True] and zb[1] == 4.0
    assert reader.read(a)[1][0] == 1.0     # from the cache, still right


def test_road_reader_matches_the_road_nodes_encoder():
    from road_profile.nodes.road_node import ChunkEncoder
    z = RNG.normal(size=350) * 0.01
    chunks = ChunkEncoder(1_000_000).encode(z, 2000, 100)
    reader = RoadChunkReader()
    got = [reader.read(c) for c in chunks]
    assert np.array_equal(np.concatenate([g[1] for g in got]), z)
    assert np.array_equal(np.concatenate([g[0] for g in got]),
                          (2000 + np.arange(350)) * 1_000_000)


@pytest.mark.parametrize("trial", range(20))
def test_joint_state_reader_equals_rclpy_for_any_lengths(trial):
    reader = JointStateReader()
    for _ in range(5):                  # several layouts through one reader (the cache)
        n = [int(RNG.integers(0, 5)) for _ in range(3)]
        names = [f"j{i}" * int(RNG.integers(1, 4)) for i in range(int(RNG.integers(0, 4)))]
        m = JointState(name=names, position=_values(n[0]) if n[0] else [],
                       velocity=_values(n[1]) if n[1] else [],
                       effort=_values(n[2]) if n[2] else [])
        m.header.frame_id = ["seat_link", "seat_lin2", ""][int(RNG.integers(0, 3))]
        _stamp(m, int(RNG.integers(-2**31, 2**31 - 1)), int(RNG.integers(0, 2**32 - 1)))
        data = serialize_message(m)
        s = reader.read(data)
        ref = deserialize_message(data, JointState)
        assert (s.sec, s.nanosec) == (ref.header.stamp.sec, ref.header.stamp.nanosec)
        assert s.frame_id == ref.header.frame_id
        assert list(s.position) == list(ref.position)
        assert list(s.velocity) == list(ref.velocity)
        assert list(s.effort) == list(ref.effort)


def test_joint_state_reader_tells_frames_of_equal_length_apart():
    reader = JointStateReader()
    a, b = state_template("seat_link"), state_template("seat_lnk2")
    v = [0.0] * 9
    assert reader.read(a.encode(1, 2, *v)).frame_id == "seat_link"
    assert reader.read(b.encode(1, 2, *v)).frame_id == "seat_lnk2"
    assert reader.read(a.encode(1, 2, *v)).frame_id == "seat_link"


@pytest.mark.parametrize("cut", [0, 3, 10, 40, 100])
def test_truncated_bytes_raise_cdr_error(cut):
    data = state_template("seat_link").encode(1, 2, *([1.0] * 9))
    with pytest.raises(CdrError):
        JointStateReader().read(data[:cut])
    road = serialize_message(_trajectory([([1.0], [], [], 1, 0)] * 5))
    with pytest.raises(CdrError):
        RoadChunkReader().read(road[:cut])

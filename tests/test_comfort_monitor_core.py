"""The comfort monitor's core (seat_control.comfort.monitor), without ROS.

IMU messages are serialised by an independent CDR writer (rosbags), fed in random batches
with bad ones among them and samples missing, and what the core reports is checked against
the offline ISO 2631-1 functions (``evaluate``, ``weighted_acceleration``, ``running_rms``)
on the same record, its missing samples interpolated by ``numpy.interp``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from seat_control.comfort import classify, evaluate, running_rms, weighted_acceleration
from seat_control.comfort.monitor import MonitorCore, TickSchedule, fresh_bag_dir

FS_HZ = 1000.0
DT_NS = 1_000_000
T0_NS = 1_797_000_000_000_000_000
G = 9.80665
_TS = get_typestore(Stores.ROS2_JAZZY)
_T = _TS.types


def _imu(stamp_ns: int, az: float, frame: str = "seat_link") -> bytes:
    """A sensor_msgs/msg/Imu as CDR bytes, written by rosbags."""
    v0 = _T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    msg = _T["sensor_msgs/msg/Imu"](
        header=_T["std_msgs/msg/Header"](
            stamp=_T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9,
                                                    nanosec=stamp_ns % 10**9),
            frame_id=frame),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.array([-1.0] + [0.0] * 8),
        angular_velocity=v0, angular_velocity_covariance=np.zeros(9),
        linear_acceleration=_T["geometry_msgs/msg/Vector3"](x=0.1, y=-0.2, z=az),
        linear_acceleration_covariance=np.zeros(9))
    return bytes(_TS.serialize_cdr(msg, "sensor_msgs/msg/Imu"))


def _signal(n: int, seed: int) -> np.ndarray:
    """Seat acceleration [m/s^2] as the IMU reports it (specific force: + g)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS_HZ
    a = sum(amp * np.sin(2 * np.pi * f * t + ph) for amp, f, ph in
            [(0.4, 1.3, 0.2), (0.25, 4.7, 1.0), (0.1, 11.0, 2.0), (0.05, 37.0, 0.5)])
    return G + a + rng.normal(0.0, 0.03, n)


def _drive(seed: int, gravity_m_s2: float):
    """Feed a 6 s record through the core; returns the core, the weighted output, the
    reference record (gaps interpolated, gravity removed) and what was injected."""
    rng = np.random.default_rng(seed)
    n = 6000
    a = _signal(n, seed)
    sent = np.ones(n, dtype=bool)
    gaps = 0
    for start in rng.choice(np.arange(100, n - 100), size=6, replace=False):
        sent[start:start + int(rng.integers(1, 6))] = False        # the plant skipped these
    sent[[0, n - 1]] = True
    gaps = int(np.sum(np.diff(sent.astype(int)) == -1))
    now_ns = T0_NS + n * DT_NS
    bad = dict(dropped_malformed=0, dropped_nonfinite=0, dropped_frame=0,
               dropped_backwards=0, dropped_future=0)
    stream: list[bytes] = []
    last_ns = None
    for k in np.flatnonzero(sent):
        jitter = int(rng.integers(-200_000, 200_000))            # still rounds to sample k
        stamp = T0_NS + int(k) * DT_NS + jitter
        stream.append(_imu(stamp, float(a[k])))
        last_ns = stamp
        r = rng.random()
        if r < 0.01:
            stream.append(_imu(stamp + DT_NS // 3, math.nan)); bad["dropped_nonfinite"] += 1
        elif r < 0.02:
            stream.append(_imu(stamp + DT_NS // 3, 1.0, "not_the_seat"))
            bad["dropped_frame"] += 1
        elif r < 0.03:
            stream.append(_imu(last_ns, 5.0)); bad["dropped_backwards"] += 1   # a duplicate
        elif r < 0.035:
            stream.append(_imu(now_ns + 10 * 10**9, 5.0)); bad["dropped_future"] += 1
        elif r < 0.04:
            stream.append(b"\x00\x01\x00\x00\x07"); bad["dropped_malformed"] += 1
    core = MonitorCore(FS_HZ, gravity_m_s2=gravity_m_s2, frame_id="seat_link",
                       max_future_s=1.0, waiting_for="/seat/imu")
    out, i = [], 0
    while i < len(stream):
        m = int(rng.integers(1, 250))
        out.append(core.push_raw(stream[i:i + m], now_ns))
        i += m
    k_sent = np.flatnonzero(sent)
    ref = np.interp(np.arange(n), k_sent, a[k_sent]) - gravity_m_s2
    return core, np.concatenate(out), ref, dict(bad, gaps=gaps, missing=int((~sent).sum()))


@pytest.mark.parametrize("seed,gravity", [(1, G), (2, G), (3, 0.0)])
def test_the_metrics_equal_the_offline_evaluation_of_the_same_samples(seed, gravity):
    core, aw, ref, injected = _drive(seed, gravity)
    want = evaluate(ref, FS_HZ)
    assert aw == pytest.approx(weighted_acceleration(ref, FS_HZ), rel=1e-9, abs=1e-12)
    got = core.metric_values()
    assert got["aw_rms"] == pytest.approx(want.aw_rms, rel=1e-9)
    assert got["vdv"] == pytest.approx(want.vdv, rel=1e-9)
    assert got["mtvv"] == pytest.approx(want.mtvv, rel=1e-9)
    assert got["crest_factor"] == pytest.approx(want.crest_factor, rel=1e-9)
    assert got["running_rms"] == pytest.approx(
        running_rms(weighted_acceleration(ref, FS_HZ), FS_HZ)[-1], rel=1e-9)
    c = core.counters
    assert c["samples"] == ref.size - injected["missing"]
    assert c["samples_filled"] == injected["missing"]
    for k in ("dropped_malformed", "dropped_nonfinite", "dropped_frame", "dropped_backwards",
              "dropped_future", "gaps"):
        assert c[k] == injected[k], k
    st = core.status()
    dropped = sum(v for k, v in injected.items() if k.startswith("dropped"))
    assert dropped > 0 and st.level == "WARN"
    assert st.message == (f"a_w = {want.aw_rms:.3f} m/s^2: {', '.join(classify(want.aw_rms))}"
                          f"; {dropped} bad samples dropped")
    assert st.values["a8"] == pytest.approx(want.a8, rel=1e-9)
    assert st.values["vdv_exposure"] == pytest.approx(want.vdv_exposure, rel=1e-9)
    assert st.values["duration_s"] == pytest.approx(ref.size / FS_HZ)
    finals = core.metric_values(("aw_rms", "mtvv", "vdv", "crest_factor"))
    assert set(finals) == {"aw_rms", "mtvv", "vdv", "crest_factor"}


def test_before_the_first_sample_and_in_the_first_second():
    core = MonitorCore(FS_HZ, gravity_m_s2=G, frame_id="seat_link", waiting_for="/seat/imu")
    st = core.status()
    assert (st.level, st.message) == ("WARN", "waiting for /seat/imu")
    assert core.metric_values() == {} and not core.has_samples
    a = _signal(500, 7)
    core.push_raw([_imu(T0_NS + k * DT_NS, float(a[k])) for k in range(500)], T0_NS)
    got = core.metric_values()
    # no full 1 s window yet: neither the running RMS nor the MTVV is defined
    assert set(got) == {"aw_rms", "vdv", "crest_factor"}
    assert got["aw_rms"] == pytest.approx(
        float(np.sqrt(np.mean(weighted_acceleration(a - G, FS_HZ) ** 2))), rel=1e-9)
    st = core.status()
    assert st.level == "OK" and "dropped" not in st.message
    assert st.values["samples"] == 500 and st.values["dropped_frame"] == 0


def test_a_frame_filter_of_nothing_accepts_any_frame():
    core = MonitorCore(FS_HZ, frame_id="")
    core.push_raw([_imu(T0_NS + k * DT_NS, 0.1, f"f{k % 3}") for k in range(10)], T0_NS)
    assert core.counters["samples"] == 10 and core.counters["dropped_frame"] == 0


def test_a_bad_rate_is_refused():
    with pytest.raises(ValueError, match="fs"):
        MonitorCore(10.0)


@pytest.mark.parametrize("rate_hz,period_s", [(10.0, 0.1), (2.0, 0.1), (100.0, 0.01),
                                              (0.1, 0.1), (20.0, 0.05)])
def test_the_tick_schedule_keeps_the_rates(rate_hz, period_s):
    s = TickSchedule(rate_hz, drain_s=0.1, diag_period_s=1.0)
    assert s.period_s == pytest.approx(period_s)
    n = 2000
    due = [s.tick() for _ in range(n)]
    span_s = n * s.period_s
    # the rates over the span, to within one event
    assert abs(sum(m for m, _ in due) - span_s * rate_hz) <= 1
    assert abs(sum(d for _, d in due) - span_s / 1.0) <= 1
    assert any(m and d for m, d in due)   # one tick can do both


def test_a_fresh_bag_dir_never_writes_over_an_earlier_bag(tmp_path):
    d = tmp_path / "mon"
    assert fresh_bag_dir(d) == d                      # absent
    d.mkdir()
    assert fresh_bag_dir(str(d)) == d                 # empty
    (d / "mon_0.mcap").write_bytes(b"x")
    assert fresh_bag_dir(d) == tmp_path / "mon_1"
    (tmp_path / "mon_1").mkdir()
    (tmp_path / "mon_1" / "f").write_bytes(b"x")
    (tmp_path / "mon_2").write_bytes(b"a file, not a directory")
    assert fresh_bag_dir(d) == tmp_path / "mon_3"

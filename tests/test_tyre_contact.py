"""Time off the road: the time with the total tyre force Z = Z_st + Z_dyn <= 0, where the
linear tyre model no longer holds. A constructed force with known intervals; the engine's,
the comparison's and the replay analysis' value against a count made here from the
equations (Table 1 and eq. 26 with the positive-up sign, docs/model.md), not through
seat_sim.tyre.
"""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from seat_common.bag import BagWriter
from seat_sim.errors import ParameterError
from seat_sim.params import GRAVITY_M_S2, TABLE1
from seat_sim.tyre import time_off_road
from seat_study.engine import RESULT_KEYS, Scenario, run_scenario

DT = 1e-3
#: D road at 60 km/h, seed 0, 250 m: the wheel leaves the road (docs/fidelity.md, 3.1)
OFF = dict(road_class="D", speed_kmh=60.0, seed=0)


def _independent_total_force_n(x: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Z = (m1 + m2 + m3) g - k3 (z3 - zeta) [N], written out from Table 1."""
    p = TABLE1
    return (p.m1 + p.m2 + p.m3) * GRAVITY_M_S2 - p.k3 * (x[:, 4] - zeta)


def _independent_off_road_s(z: np.ndarray) -> float:
    return sum(DT for v in z.tolist() if v <= 0.0)


def test_constructed_force_gives_its_known_time_off_the_road():
    z = np.full(2000, 20e3)
    z[100:117] = -3e3          # 17 ms airborne
    z[500:516] = -1.0          # 16 ms
    z[900] = 0.0               # touching with no force: no contact force either, 1 ms
    z[1500:1510] = 1e-6        # just loaded: on the road
    s, share = time_off_road(z, DT)
    assert s == pytest.approx(0.034, abs=1e-12)
    assert share == pytest.approx(34 / 2000, abs=1e-15)
    assert time_off_road(np.full(10, 45e3), DT) == (0.0, 0.0)
    assert time_off_road(np.array([]), DT) == (0.0, 0.0)
    assert time_off_road(z, 2e-3)[0] == pytest.approx(0.068)    # each sample counts dt
    with pytest.raises(ParameterError, match="dt_s must be a finite number > 0 s, got 0"):
        time_off_road(z, 0.0)


def test_engine_time_off_the_road_equals_an_independent_count():
    r = run_scenario(Scenario(controller="passive", **OFF))
    z = _independent_total_force_n(r.trajectory.x, r.trajectory.zeta)
    np.testing.assert_allclose(r.tyre_force_n, z, rtol=0, atol=1e-6)
    want = _independent_off_road_s(z)
    assert want > 0.0                        # this drive does leave the road
    assert r.summary["tyre_off_road_s"] == pytest.approx(want, abs=1e-12)
    assert r.summary["tyre_off_road_fraction"] == pytest.approx(want / DT / z.size)
    assert r.summary["tyre_force_min"] == pytest.approx(float(z.min()), abs=1e-6)
    assert z.min() < 0
    assert {"tyre_off_road_s", "tyre_off_road_fraction"} <= set(RESULT_KEYS)
    # a smooth road keeps the wheel on it
    a = run_scenario(Scenario(road_class="A", speed_kmh=120.0, controller="lqr"))
    assert a.summary["tyre_off_road_s"] == 0.0 and a.summary["tyre_force_min"] > 0


def test_comparison_row_counts_the_same_time_off_the_road():
    from seat_study.compare import CompareScenario, compare_markdown, run_one
    cs = CompareScenario("random", OFF["road_class"], OFF["speed_kmh"], 250.0, OFF["seed"])
    row = run_one(cs, "passive")
    r = run_scenario(cs.scenario("passive"))
    want = _independent_off_road_s(_independent_total_force_n(r.trajectory.x,
                                                              r.trajectory.zeta))
    assert want > 0
    assert row["tyre_off_road_s"] == pytest.approx(want, abs=1e-12)
    md = compare_markdown([row])
    cell = f"{row['tyre_force_min_n'] / 1e3:.1f} / {want * 1e3:.0f} ("
    assert f"| D | 60 | 0 | {cell}" in md


def _tyre_bag(path, z_dyn: np.ndarray, skip: frozenset = frozenset()):
    """A 1 kHz bag with the seat IMU at rest and /bus/tyre_force = ``z_dyn`` [N]."""
    t0 = 1_700_000_000_000_000_000
    imu, ty = Imu(), WrenchStamped()
    imu.header.frame_id = "seat_link"
    imu.linear_acceleration.z = GRAVITY_M_S2
    with BagWriter(path, fsync=False) as w:
        w.add_topic("/seat/imu", "sensor_msgs/msg/Imu")
        w.add_topic("/bus/tyre_force", "geometry_msgs/msg/WrenchStamped")
        for k, f in enumerate(z_dyn.tolist()):
            if k in skip:
                continue
            ns = t0 + k * 1_000_000
            for m in (imu, ty):
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 10**9)
            ty.wrench.force.z = f
            w.write("/seat/imu", serialize_message(imu), ns + 10_000, ns)
            w.write("/bus/tyre_force", serialize_message(ty), ns + 20_000, ns)
    return path


def test_replay_analysis_reports_the_time_off_the_road(tmp_path):
    from seat_analysis.extract import load_run
    from seat_analysis.pipeline import signal_summary
    from seat_analysis.report import _signal_blocks
    z_st = TABLE1.static_tyre_force_n
    z_dyn = np.full(3000, 1000.0)
    z_dyn[1000:1025] = -z_st - 500.0     # 25 ms with Z = -500 N
    skip = frozenset({2500})             # a sample the recorder lost: the period stays 1 ms
    s = signal_summary(load_run(_tyre_bag(tmp_path / "bag", z_dyn, skip)))
    assert s["lost_contact_samples"] == 25
    assert s["tyre_off_road_s"] == pytest.approx(0.025, abs=1e-12)
    assert s["tyre_off_road_fraction"] == pytest.approx(25 / 2999)
    assert s["tyre_force_min_n"] == pytest.approx(-500.0, abs=1e-6)
    text = " ".join(b[1] for b in _signal_blocks({"signals": s}) if b[0] == "p")
    assert "minimum -0.5 kN" in text and "off the road 25 ms (0.83 % of the samples)" in text
    # on the road all the time
    s = signal_summary(load_run(_tyre_bag(tmp_path / "bag2", np.zeros(500))))
    assert (s["lost_contact_samples"], s["tyre_off_road_s"]) == (0, 0.0)

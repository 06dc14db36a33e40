"""The re-simulation from the plant's record (seat_analysis.resim), on synthetic runs
made by the offline engine, with no ROS: what it accepts, what it detects, and its counts."""
from __future__ import annotations

import numpy as np
import pytest

from seat_control.closed_loop import simulate_with_ages
from seat_common.interfaces import APPLIED_FRESH, APPLIED_HELD, APPLIED_PASSIVE
from seat_sim.model import equilibrium_state
from seat_sim.params import TABLE1
from seat_analysis.extract import RunData
from seat_analysis.resim import applied_counts, resimulate
from seat_study.engine import Scenario, _model, controller_for, road_samples
from seatstack.errors import BagError

T0 = 1_700_000_000_000_000_000


def _run(n: int = 3000, ages: np.ndarray | None = None) -> tuple[RunData, np.ndarray]:
    sc = Scenario(road_class="C", speed_kmh=60, seed=4, distance_m=None, duration_s=n / 1000)
    z = road_samples(sc)
    ages = np.zeros(n, np.int64) if ages is None else ages
    tr = simulate_with_ages(_model(sc.plant, 1e-3), controller_for(sc), z, ages,
                            equilibrium_state(z[0]))
    d = RunData(path=None)
    d.state_stamp_ns = T0 + np.arange(n, dtype=np.int64) * 1_000_000
    d.x = tr.x
    d.applied_stamp_ns = d.state_stamp_ns[:-1]
    d.applied_u = tr.u[:-1]
    d.applied_why = np.where(ages[:-1] == 0, APPLIED_FRESH,
                             np.where(ages[:-1] > 0, APPLIED_HELD, APPLIED_PASSIVE))
    d.applied_age = ages[:-1]
    return d, z


def test_a_consistent_record_replays_exactly():
    d, z = _run()
    r = resimulate(d, z, TABLE1)
    assert r.max_rel_error == 0.0 and r.coverage == 1.0 and r.segments == 1


def test_a_wrong_applied_command_is_detected():
    d, z = _run()
    d.applied_u = d.applied_u.copy()
    d.applied_u[1500] += 1e-3            # one step's command off by 0.1 %
    assert resimulate(d, z, TABLE1).max_rel_error > 1e-6


def test_a_wrong_plant_is_detected():
    from dataclasses import replace
    d, z = _run()
    assert resimulate(d, z, replace(TABLE1, k1=TABLE1.k1 * 1.001)).max_rel_error > 1e-6


def test_lost_samples_are_replayed_stretch_by_stretch():
    d, z = _run()
    keep = np.ones(len(d.state_stamp_ns), bool)
    keep[1000:1100] = False              # the recorder lost 100 states
    d.state_stamp_ns, d.x = d.state_stamp_ns[keep], d.x[keep]
    r = resimulate(d, z, TABLE1)
    assert r.segments == 2 and r.max_rel_error == 0.0
    assert r.steps == 2999 - 101 and r.coverage == pytest.approx((2999 - 101) / 2999)


def test_no_record_is_an_error():
    d, z = _run()
    d.applied_stamp_ns = np.zeros(0, np.int64)
    with pytest.raises(BagError, match="no applied-command record"):
        resimulate(d, z, TABLE1)


def test_counts_and_longest_non_fresh_run():
    ages = np.zeros(3000, np.int64)
    ages[100:103] = [1, 2, 3]
    ages[500:515] = np.r_[np.arange(1, 10), [-1] * 6]
    d, _ = _run(ages=ages)
    c = applied_counts(d)
    assert c["steps"] == 2999 and c["held"] == 3 + 9 and c["passive"] == 6
    assert c["fresh"] == 2999 - 18 and c["longest_non_fresh"] == 15

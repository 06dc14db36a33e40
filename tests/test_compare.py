"""``seatstack study --compare``: every controller on random roads and humps (no ROS)."""
from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from seat_study.compare import (COMPARE_KEYS, CompareScenario, _hits, compare_scenarios,
                                     run_compare, run_one, write_compare)

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]


def test_end_stop_hits_count_entries_and_time_beyond():
    limit = 0.05
    s = np.array([0.0, 0.049, 0.05, 0.06, 0.04, -0.051, -0.06, 0.0, 0.05])
    hits, n, peak = _hits(s, limit)
    assert (hits, n, peak) == (3, 5, 0.06)         # entries at 2, 5 and 8; samples 2,3,5,6,8
    assert _hits(np.full(4, 0.07), limit)[:2] == (1, 4)     # beyond from the first sample


def test_the_scenarios_are_the_papers_14_and_the_hump_sets():
    drives = compare_scenarios(seeds=(0,), distance_m=100.0)
    kinds = [d.kind for d in drives]
    assert kinds.count("random") == 14
    assert kinds.count("hump") == kinds.count("hump-worn") == 9     # 3 heights x 3 speeds
    humps = {(d.hump_height_m, d.speed_kmh) for d in drives if d.kind == "hump"}
    assert humps == {(h, v) for h in (0.05, 0.075, 0.1) for v in (20.0, 30.0, 40.0)}
    worn = next(d for d in drives if d.kind == "hump-worn").scenario("lqr")
    new = next(d for d in drives if d.kind == "hump").scenario("lqr")
    assert worn.plant.k1 == pytest.approx(0.8 * new.plant.k1)
    assert worn.plant.c1 == pytest.approx(0.8 * new.plant.c1)
    assert worn.design == new.plant               # designed on the new seat


def test_on_random_roads_the_mpc_is_the_lqr_to_within_its_grid():
    """No limit is reached on the paper's random roads, so the MPC is the discrete LQR of
    its 5 ms grid: the same a_w as the (continuous) LQR to within 1 %."""
    rows = run_compare(("passive", "lqr", "mpc"), distance_m=40.0, sets=("random",))
    assert len(rows) == 14 * 3
    assert all(set(r) == set(COMPARE_KEYS) for r in rows)
    by = {(r["road_class"], r["speed_kmh"], r["controller"]): r for r in rows}
    for (c, v, ctrl), r in by.items():
        if ctrl == "mpc":
            assert r["aw_rms"] == pytest.approx(by[(c, v, "lqr")]["aw_rms"], rel=0.01)
            assert r["end_stop_hits"] == 0
        if ctrl != "passive":
            assert r["aw_rms"] < by[(c, v, "passive")]["aw_rms"]
        assert r["event_vdv_m_s175"] is None       # no hump here


def test_on_the_worn_seat_hump_the_lqr_hits_the_end_stop_and_the_mpc_does_not():
    cs = CompareScenario("hump-worn", "B", 30.0, 80.0, 0, 0.1)
    lqr, mpc = run_one(cs, "lqr"), run_one(cs, "mpc")
    assert lqr["end_stop_hits"] >= 1 and lqr["peak_stroke_m"] > 0.05
    assert mpc["end_stop_hits"] == 0 and mpc["peak_stroke_m"] <= 0.05
    for r in (lqr, mpc):
        # the hump is the shock: the event window holds the run's peak stroke, and ISO
        # 2631-1's check says the r.m.s. alone does not describe it
        assert r["event_peak_stroke_m"] == pytest.approx(r["peak_stroke_m"])
        assert not r["basic_method_sufficient"]
        assert r["event_vdv_m_s175"] > 0


@pytest.mark.slow
def test_study_compare_cli_writes_tables_and_figures(tmp_path):
    import matplotlib.image as mpimg
    out = tmp_path / "cmp"
    p = subprocess.run([*SEATSTACK, "study", "--compare", "passive,lqr,mpc", "--distance",
                        "40", "--out", str(out), "--quiet"], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    assert "| mean over the scenarios |" in p.stdout
    with open(out / "compare.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == (14 + 9 + 9) * 3
    md = (out / "compare.md").read_text()
    for title in ("## Random roads", "## Humps (class B road, new seat)",
                  "## Humps on a worn seat"):
        assert title in md
    for name in ("compare_aw_random.png", "compare_hump_stroke.png",
                 "compare_hump_timeseries.png", "compare_limits.png"):
        img = mpimg.imread(out / name)
        assert img.shape[0] > 200 and img.shape[1] > 400


def test_write_compare_without_figures(tmp_path):
    rows = [run_one(CompareScenario("random", "B", 60.0, 20.0, 0), c) for c in ("lqr", "mpc")]
    paths = write_compare(rows, tmp_path, figures=False)
    assert [p.name for p in paths] == ["compare.csv", "compare.json", "compare.md"]
    assert "| B | 60 |" in (tmp_path / "compare.md").read_text()

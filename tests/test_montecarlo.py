"""``seatstack study --monte-carlo N`` (seatstack/study/montecarlo*.py).

- the draw: within the documented ranges, the same for the same seed, a larger N keeps the
  first scenarios, bad ranges refused by name;
- one job is the ordinary study path: a drawn scenario's a_w equals the study's wear and
  mass sweep rows for the same plant, road and speed (run_study, the one engine);
- the summary equals numpy's statistics recomputed from montecarlo.csv;
- a real ``dask.distributed`` LocalCluster of 2 worker processes gives exactly the serial
  rows; a worker SIGKILLed in the middle of a scenario is replaced, the scenario runs again,
  and every scenario is counted once;
- the CLI: bad input is one ``ERROR:`` line naming the option (exit 2); ``--jobs 2`` writes
  the same files as ``--jobs 1``.

The cluster tests start worker processes, so they are marked ``slow``.
"""
from __future__ import annotations

import csv
import functools
import json
import os
import signal

import numpy as np
import pytest
from cluster_helpers import first_time, local_cluster

from seatstack.cli import main
from seat_study.errors import StudyError
from seat_study.parallel import Backend
from seat_study.montecarlo import (PAPER_SPEED_RANGES_KMH, ROAD_SEED_MAX, McDraw,
                                        McRanges, draw_scenarios, parse_range)
from seat_study.montecarlo_job import McJob, run_job
from seat_study.montecarlo_report import summarize, write_monte_carlo
from seat_study.montecarlo_run import run_monte_carlo
from seat_study.runner import StudyConfig, run_study

CTRLS = ("passive", "lqr", "pid")
DIST_M = 40.0


# -- job wrappers: module level, Dask pickles them by reference ---------------------------
def record_pid(job: McJob, log: str) -> dict:
    """The real job; notes which worker process ran which scenario."""
    out = run_job(job)
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(f"{os.getpid()} {job.draw.index}\n")
    return out


def kill_worker_once(job: McJob, marker: str, victim: int, log: str) -> dict:
    """SIGKILLs its own worker the first time it starts scenario ``victim``; else the real
    job, logging each completion."""
    if job.draw.index == victim and first_time(marker):
        os.kill(os.getpid(), signal.SIGKILL)
    out = run_job(job)
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(f"{job.draw.index}\n")
    return out


@pytest.fixture(scope="module")
def serial():
    """The reference: 6 scenarios x 3 controllers, 30 m each, in this process."""
    return run_monte_carlo(6, seed=5, controllers=CTRLS, distance_m=DIST_M)


# -- the draw ------------------------------------------------------------------------------
def test_draws_respect_the_papers_ranges():
    draws = draw_scenarios(400, seed=1)
    assert [d.index for d in draws] == list(range(400))
    assert {d.road_class for d in draws} == {"A", "B", "C", "D"}
    for d in draws:
        lo, hi = PAPER_SPEED_RANGES_KMH[d.road_class]
        assert lo <= d.speed_kmh <= hi
        assert 50.0 <= d.driver_mass_kg <= 120.0
        assert 0.5 <= d.k1_factor <= 1.0 and 0.5 <= d.c1_factor <= 1.0
        assert 0 <= d.road_seed < ROAD_SEED_MAX
        assert round(d.speed_kmh, 1) == d.speed_kmh and round(d.k1_factor, 3) == d.k1_factor
        p = d.plant()
        assert p.m1 == 20.0 + d.driver_mass_kg
        assert p.k1 == 20000.0 * d.k1_factor and p.c1 == 1000.0 * d.c1_factor
    # spread over the ranges, not stuck at a value: D is driven 40-60 km/h, A up to 120
    a = [d.speed_kmh for d in draws if d.road_class == "A"]
    assert max(a) > 110 and min(a) < 50
    assert max(d.speed_kmh for d in draws if d.road_class == "D") <= 60
    assert len({d.k1_factor for d in draws}) > 200 and len({d.road_seed for d in draws}) == 400
    # k1 and c1 are drawn apart
    assert abs(np.corrcoef([d.k1_factor for d in draws], [d.c1_factor for d in draws])[0, 1]
               ) < 0.2


def test_overridden_ranges_are_respected():
    rg = McRanges(classes=("b", "ISO-E"), driver_mass_kg=(80.0, 80.0), wear=(0.9, 1.0),
                  speed_kmh=(20.0, 30.0))
    draws = draw_scenarios(100, seed=2, ranges=rg)
    assert {d.road_class for d in draws} == {"B", "ISO-E"}
    assert all(d.driver_mass_kg == 80.0 for d in draws)
    assert all(20.0 <= d.speed_kmh <= 30.0 and 0.9 <= d.c1_factor <= 1.0 for d in draws)


def test_the_draw_is_reproducible_and_a_larger_n_keeps_the_first_scenarios():
    assert draw_scenarios(20, seed=7) == draw_scenarios(20, seed=7)
    assert draw_scenarios(20, seed=7) != draw_scenarios(20, seed=8)
    assert draw_scenarios(50, seed=7)[:20] == draw_scenarios(20, seed=7)


@pytest.mark.parametrize("kw,match", [
    (dict(n=0), "--monte-carlo: give at least 1 scenario, got 0"),
    (dict(n=3, seed=-1), "--seed must be an integer >= 0"),
    (dict(n=3, ranges="mass"), "--mc-mass: the high bound 50 is below the low bound 120"),
    (dict(n=3, ranges="wear"), "--mc-wear: the low bound must be > 0"),
    (dict(n=3, ranges="class"), "--classes: unknown road class 'Q'"),
])
def test_bad_draws_are_refused_by_name(kw, match):
    with pytest.raises(StudyError, match=match):
        ranges = {"mass": lambda: McRanges(driver_mass_kg=(120.0, 50.0)),
                  "wear": lambda: McRanges(wear=(0.0, 1.0)),
                  "class": lambda: McRanges(classes=("A", "Q"))}.get(kw.pop("ranges", None))
        draw_scenarios(**kw, **({"ranges": ranges()} if ranges else {}))


def test_parse_range():
    assert parse_range("--mc-mass", "60:110") == (60.0, 110.0)
    assert parse_range("--mc-mass", "80") == (80.0, 80.0)
    with pytest.raises(StudyError, match="--mc-wear: expected LOW:HIGH"):
        parse_range("--mc-wear", "0.5-1")


# -- one job is the study's engine ---------------------------------------------------------
def test_a_scenario_equals_the_studys_wear_and_mass_sweeps():
    """The study's sweeps drive B 100 km/h on road seed 3 with the seat worn to 70 % (driver
    80 kg) and with a 60 kg driver (new seat), designed on Table 1; the same drawn values
    through a Monte Carlo job give the same figures, to the last bit."""
    res = run_study(StudyConfig(classes=("B",), seeds=(3,), distance_m=30.0))
    wear = {r["controller"]: r for r in res.wear if r["wear_factor"] == 0.7}
    mass = {r["controller"]: r for r in res.mass if r["driver_mass_kg"] == 60.0}
    for draw, ref in ((McDraw(0, "B", 100.0, 80.0, 0.7, 0.7, 3), wear),
                      (McDraw(1, "B", 100.0, 60.0, 1.0, 1.0, 3), mass)):
        got = run_job(McJob(draw, ("passive", "lqr"), 30.0))["results"]
        for c in ("passive", "lqr"):
            assert got[c]["aw_rms"] == ref[c]["aw_rms"]
            assert got[c]["u_max_abs"] == ref[c]["u_max_abs"]
            assert got[c]["tyre_force_min_n"] == ref[c]["tyre_force_min"]
        assert got["lqr"]["aw_rms"] < got["passive"]["aw_rms"]


def test_a_duration_drives_that_long():
    draw = McDraw(0, "C", 72.0, 75.0, 0.8, 0.6, 11)
    by_time = run_job(McJob(draw, ("lqr",), None, 2.0))["results"]["lqr"]
    by_dist = run_job(McJob(draw, ("lqr",), 40.0))["results"]["lqr"]      # 40 m = 2 s
    assert by_time == by_dist


# -- the summary and the files -------------------------------------------------------------
def test_summary_equals_numpys_statistics_of_the_csv(serial, tmp_path):
    files = write_monte_carlo(serial, tmp_path)
    assert {p.name for p in files} == {"montecarlo.csv", "montecarlo.json", "montecarlo.md",
                                       "mc_aw.png", "mc_params.png"}
    with open(tmp_path / "montecarlo.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 * len(CTRLS)
    aw = np.array([[float(r["aw_rms"]) for r in rows if r["controller"] == c] for c in CTRLS]).T
    summary = {s["controller"]: s for s in summarize(serial.rows, CTRLS)}
    best = np.argmin(aw, axis=1)
    for j, c in enumerate(CTRLS):
        s, a = summary[c], aw[:, j]
        assert s["n"] == 6
        assert s["aw_mean"] == np.mean(a) and s["aw_std"] == np.std(a, ddof=1)
        assert [s["aw_p5"], s["aw_p50"], s["aw_p95"]] == list(np.percentile(a, [5, 50, 95]))
        assert s["aw_max"] == np.max(a)
        assert s["best"] == int(np.sum(best == j))
        if c == "passive":
            assert s["reduction_p50"] is None
            continue
        red = 1.0 - a / aw[:, 0]
        assert s["reduction_p50"] == np.percentile(red, 50)
        assert s["reduction_min"] == np.min(red)
        csv_red = [float(r["aw_reduction_vs_passive"]) for r in rows if r["controller"] == c]
        assert csv_red == list(red)
    assert sum(s["best"] for s in summary.values()) == 6
    doc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert doc["config"]["n"] == 6 and doc["config"]["seed"] == 5
    assert [s["scenario"] for s in doc["scenarios"]] == [f"mc{i:04d}" for i in range(6)]
    assert doc["summary"] == summarize(serial.rows, CTRLS)
    md = (tmp_path / "montecarlo.md").read_text()
    assert "| lqr | " in md and "## Median a_w" in md


# -- the cluster ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def client():
    """One LocalCluster of 2 worker processes for the module (what ``--jobs 2`` makes)."""
    with local_cluster() as cl:
        yield cl


@pytest.mark.slow
def test_a_cluster_of_two_workers_gives_exactly_the_serial_rows(serial, client, tmp_path):
    log = tmp_path / "pids.log"
    dist = run_monte_carlo(6, seed=5, controllers=CTRLS, distance_m=DIST_M,
                           backend=Backend("local", workers=2), client=client,
                           job_fn=functools.partial(record_pid, log=str(log)))
    assert dist.draws == serial.draws
    assert dist.rows == serial.rows            # every float, exactly
    assert not dist.failures
    ran = [line.split() for line in log.read_text().splitlines()]
    assert sorted(int(i) for _pid, i in ran) == list(range(6))
    assert len({pid for pid, _i in ran}) == 2  # both workers took scenarios
    assert str(os.getpid()) not in {pid for pid, _i in ran}


@pytest.mark.slow
def test_a_worker_killed_mid_run_is_retried_and_nothing_is_counted_twice(serial, client,
                                                                         tmp_path):
    marker, log = tmp_path / "killed", tmp_path / "done.log"
    dist = run_monte_carlo(6, seed=5, controllers=CTRLS, distance_m=DIST_M,
                           backend=Backend("local", workers=2), client=client,
                           job_fn=functools.partial(kill_worker_once, marker=str(marker),
                                                    victim=2, log=str(log)))
    assert marker.exists()                     # a worker really died in scenario 2
    assert not dist.failures
    assert [r["index"] for r in dist.rows] == list(range(6))
    assert dist.rows == serial.rows
    done = [int(x) for x in log.read_text().split()]
    assert set(done) == set(range(6))          # a lost worker's others may run again ...
    assert done.count(2) == 1                  # ... but the killed attempt never finished
    assert summarize(dist.rows, CTRLS) == summarize(serial.rows, CTRLS)


# -- the CLI -------------------------------------------------------------------------------
@pytest.mark.parametrize("args,match", [
    (["--monte-carlo", "0"], "--monte-carlo: give at least 1 scenario, got 0"),
    (["--monte-carlo", "3", "--controllers", "lqr,pdi"],
     "--controllers: unknown controller 'pdi'; choose from lqr, lqr-paper, mpc"),
    (["--monte-carlo", "3", "--mc-mass", "120:50"], "--mc-mass: the high bound"),
    (["--monte-carlo", "3", "--mc-wear", "0:1"], "--mc-wear: the low bound must be > 0"),
    (["--monte-carlo", "3", "--mc-speed", "fast"], "--mc-speed: expected LOW:HIGH"),
    (["--monte-carlo", "3", "--classes", "A,Q"], "--classes: unknown road class 'Q'"),
    (["--monte-carlo", "3", "--duration", "-1"], "--duration must be > 0 s"),
    (["--monte-carlo", "3", "--distance", "30"],
     "--distance 30 m lasts 0.90 s at 120 km/h, the fastest speed drawn"),
    (["--monte-carlo", "3", "--jobs", "0"], "--jobs must be at least 1"),
    (["--monte-carlo", "3", "--seeds", "1"], "--seeds does not go with --monte-carlo"),
    (["--seed", "3"], "--seed needs --monte-carlo N"),
    (["--jobs", "2"], "--jobs needs --monte-carlo N"),
])
def test_cli_bad_input_is_one_error_line(tmp_path, capsys, args, match):
    rc = main(["study", "--out", str(tmp_path / "o"), "--quiet", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("ERROR:") and match in err[0], err
    assert not (tmp_path / "o").exists()


def test_cli_writes_the_report_and_prints_the_summary(tmp_path, capsys):
    rc = main(["study", "--monte-carlo", "3", "--seed", "4", "--distance", "20", "--jobs", "1",
               "--controllers", "passive,skyhook", "--mc-mass", "70:90", "--mc-speed", "50:60",
               "--out", str(tmp_path), "--no-figures"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "a_w [m/s^2] over 3 scenarios" in out and "skyhook" in out
    doc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert doc["config"]["ranges"]["driver_mass_kg"] == [70.0, 90.0]
    assert [s["driver_mass_kg"] for s in doc["scenarios"]] == [
        d.driver_mass_kg for d in draw_scenarios(3, 4, McRanges(driver_mass_kg=(70.0, 90.0),
                                                               speed_kmh=(50.0, 60.0)))]
    assert not (tmp_path / "mc_aw.png").exists()


@pytest.mark.slow
def test_cli_jobs_2_writes_the_same_results_as_jobs_1(tmp_path, capsys):
    for jobs in ("1", "2"):
        assert main(["study", "--monte-carlo", "4", "--distance", "40", "--jobs", jobs,
                     "--out", str(tmp_path / jobs), "--no-figures", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "on local (2 worker processes)" in out
    assert ((tmp_path / "1" / "montecarlo.csv").read_bytes()
            == (tmp_path / "2" / "montecarlo.csv").read_bytes())

"""``seatstack bench --lockstep``'s figures from a plant record made up here (no process):
the real-time factor, the CPU per step over the watch's window, the files it writes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from seatstack.bench.runner import lockstep_figures
from seatstack.commands import bench


def _record():
    """3001 states 0.5 ms of wall time apart (twice real time at dt = 1 ms) from t = 100 s,
    and the two unused slots of the preallocated record."""
    w = 100_000_000_000 + 500_000 * np.arange(3001, dtype=np.int64)
    return {"wake_ns": np.concatenate([w, np.zeros(2, np.int64)]), "dt_ns": 1_000_000}


def test_the_real_time_factor_is_simulated_over_wall_time_of_the_stepping():
    f = lockstep_figures(_record(), None, launched_s=90.0)
    assert f["steps"] == 3000
    assert f["sim_s"] == pytest.approx(3.0) and f["wall_s"] == pytest.approx(1.5)
    assert f["real_time_factor"] == pytest.approx(2.0)
    assert f["startup_s"] == pytest.approx(10.0)          # launched at 90 s, first step 100 s
    assert f["work_ms_per_step"] is None                   # no CPU window: no figure


def test_the_work_per_step_is_the_cpu_of_the_window_over_its_steps():
    # 100.25 .. 101.25 s holds the states 500 .. 2500: 2001 of them
    cpu = {"window_t_s": (100.25, 101.25),
           "percent": {"seat_sim": 50.0, "lqr_controller": 25.0, "launcher": None}}
    f = lockstep_figures(_record(), cpu)
    assert f["window_steps"] == 2001
    per = f["work_ms_per_step_by_process"]
    assert set(per) == {"seat_sim", "lqr_controller"}      # a process gone: no figure
    assert per["seat_sim"] == pytest.approx(0.5 / 2001 * 1e3)   # 0.5 s of CPU
    assert per["lqr_controller"] == pytest.approx(0.25 / 2001 * 1e3)
    assert f["work_ms_per_step"] == pytest.approx(0.75 / 2001 * 1e3)


def test_the_results_are_json_with_commit_machine_date_and_a_markdown_table(tmp_path):
    drive = lockstep_figures(_record(), {"window_t_s": (100.25, 101.25),
                                         "percent": {"seat_sim": 50.0}}, launched_s=90.0)
    result = {"mode": {"lockstep": True, "rt": False, "load": 0, "duration_s": 3.0},
              "drives": {"lqr": drive, "mpc": {**drive, "real_time_factor": 0.5}}}
    js, md = bench.write_lockstep_results(result, str(tmp_path / "results"),
                                          commit_id="abc123")
    doc = json.loads(js.read_text())
    assert doc["commit"] == "abc123" and doc["benchmark"] == "bench_lockstep"
    assert {"hostname", "cpus"} <= set(doc["machine"]) and doc["machine"]["cpus"] >= 1
    assert doc["date"].endswith("Z")
    assert doc["figures"]["drives"]["lqr"]["real_time_factor"] == pytest.approx(2.0)
    text = md.read_text()
    assert text.startswith("# Lockstep drives of 3 s (simulated), normal scheduling\n")
    assert "| figure | lqr | mpc |" in text
    assert "| real-time factor [-] | 2 | 0.5 |" in text
    assert f"| seat_sim [ms CPU per step] | {0.5 / 2001 * 1e3:.4g} |" in text
    assert js.name == "bench_lockstep.json" and md.name == "bench_lockstep.md"

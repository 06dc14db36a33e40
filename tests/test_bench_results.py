"""The benchmarks write their own result files (seat_common.results): the real-time
``seatstack bench``, ``benchmarks/bench_node_cpu.py`` and ``benchmarks/bench_study.py``
turn figures made up here (no process, no timing) into the JSON and the table they commit."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from seatstack.commands import bench

REPO = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _variant(p99: float, missed: int, cpu_sim: float) -> dict:
    return {"steps": 60000, "rate_hz": {"state": 1000.0, "command": 999.5},
            "period_ms": {"p50": 1.0, "p99": 1.1, "p999": 1.3, "max": 4.0},
            "latency_ms": {"p50": 0.2, "p99": p99, "p999": 0.8, "max": 9.0},
            "late_steps": 4, "missed_steps": missed, "lost_commands": 3,
            "processes": {"seat_sim": {"cpu_percent": cpu_sim, "rss_mb": 200.0},
                          "recorder": {"cpu_percent": 16.0, "rss_mb": 80.0}},
            "workdir": "/tmp/x"}


def _loop_result(**mode) -> dict:
    r = _variant(0.3, 12, 50.0)
    r["cpu"] = {"target_percent": {"recorder": 12.0, "seat_sim": None}}
    r["mode"] = {"compose": False, "rt": True, "load": 0, "duration_s": 60.0, "live": False,
                 "controller": "lqr", "no_baseline": False, **mode}
    r["baseline"] = _variant(2.4, 30000, 80.0)
    r["live"] = r["other_controller"] = None
    return r


def test_the_loop_table_has_ours_the_baseline_their_ratio_and_the_target(tmp_path):
    js, md = bench.write_loop_results(_loop_result(), str(tmp_path), commit_id="abc123")
    assert js.name == "bench_loop.json" and md.name == "bench_loop.md"
    doc = json.loads(js.read_text())
    assert doc["commit"] == "abc123" and doc["benchmark"] == "bench_loop"
    assert doc["figures"]["baseline"]["missed_steps"] == 30000
    assert "workdir" not in doc["figures"] and "workdir" not in doc["figures"]["baseline"]
    text = md.read_text()
    assert text.startswith("# The 1 kHz loop, 60 s per graph, real-time profile\n")
    assert "| figure | ours | baseline | ours/baseline | target |" in text
    assert "| latency p99 [ms] | 0.3 | 2.4 | 0.125 | <= 1 |" in text
    # at most 1 in 10 000 of the drive's steps
    assert "| missed steps | 12 | 30000 | 0.0004 | <= 6 |" in text
    assert "| rate command [Hz] | 999.5 | 999.5 | 1 | >= 998 |" in text
    assert "| CPU recorder [%] | 16 | 16 | - | <= 12 |" in text
    assert "| RSS seat_sim [MB] | 200 | 200 | - |  |" in text


def test_a_variant_of_the_bench_writes_under_its_own_name():
    assert bench.loop_results_name(_loop_result()["mode"]) == "bench_loop"
    assert bench.loop_results_name(_loop_result(compose=True, rt=False, load=2)["mode"]) \
        == "bench_loop_compose_no-rt_load2"
    assert bench.loop_results_name(_loop_result(controller="mpc", no_baseline=True)["mode"]) \
        == "bench_loop_mpc_no-baseline"


def test_an_extra_run_is_a_column_and_a_missing_baseline_a_dash(tmp_path):
    r = _loop_result(controller="mpc", no_baseline=True)
    r["baseline"] = None
    r["other_controller"] = _variant(0.55, 60, 52.0)
    rows = bench.loop_rows(r)
    p99 = next(x for x in rows if x["figure"] == "latency p99 [ms]")
    assert p99 == {"figure": "latency p99 [ms]", "ours": 0.3, "baseline": "-",
                   "ours/baseline": "-", "mpc": 0.55, "target": "<= 1"}
    _, md = bench.write_loop_results(r, str(tmp_path), commit_id="x")
    assert md.name == "bench_loop_mpc_no-baseline.md"


def test_bench_node_cpu_writes_one_row_per_process(tmp_path):
    mod = _script("bench_node_cpu")
    runs = [{"cpu_percent": {"seat_sim": 48.0, "recorder": 17.0, "launcher": None},
             "work_percent": {"seat_sim": 48.5, "recorder": 17.2, "launcher": 2.0},
             "window_s": 19.0, "run_dir": "/tmp/r"}]
    js, md = mod.write(runs, 20.0, [], False, out_dir=tmp_path, argv=["b.py"],
                       commit_id="abc")
    assert js.name == "bench_node_cpu.json"
    doc = json.loads(js.read_text())
    assert doc["figures"]["runs"][0]["cpu_percent"]["recorder"] == 17.0
    assert "run_dir" not in doc["figures"]["runs"][0]
    text = md.read_text()
    assert "| process | CPU [%] | work [%] | target [%] |" in text
    assert "| recorder | 17 | 17.2 | <= 12 |" in text
    assert "| launcher | - | 2 |  |" in text
    two = mod.results_rows(runs * 2)
    assert set(two[0]) == {"process", "CPU run 1 [%]", "work run 1 [%]", "CPU run 2 [%]",
                           "work run 2 [%]", "target [%]"}
    assert mod.results_name(["--no-rt"], cli=True) == "bench_node_cpu_no-rt_cli"


def test_bench_study_writes_the_speed_up_beside_its_goal(tmp_path):
    mod = _script("bench_study")
    f = {"runs": 28, "steps": 280000, "repeats": 3, "compiled_best_s": 0.05,
         "compiled_median_s": 0.06, "plain_best_s": 10.0, "plain_median_s": 11.0,
         "speedup": 200.0, "study_s": 14.2}
    js, md = mod.write(f, out_dir=tmp_path, argv=["bench_study.py"], commit_id="abc")
    assert json.loads(js.read_text())["figures"]["speedup"] == pytest.approx(200.0)
    text = md.read_text()
    assert "| speed-up (best / best) [x] | 200 | >= 100 |" in text
    assert "| compiled closed loop [M steps/s] | 5.6 | " in text      # 280 000 / 0.05 s
    assert "| `seatstack study` with figures [s] | 14.2 | <= 30 |" in text
    assert "study with figures" not in mod.results_rows({**f, "study_s": None})[-1]["figure"]

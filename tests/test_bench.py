"""`seatstack bench --json` runs both graphs and reports every figure, and writes them as
its result files (no timing asserts)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

KEYS = {"steps", "rate_hz", "period_ms", "latency_ms", "late_steps", "missed_steps",
        "lost_commands", "processes"}


def test_bench_json_has_every_field(tmp_path):
    p = subprocess.run([sys.executable, "-m", "seatstack.cli", "bench", "--duration", "3",
                        "--json", "--results", str(tmp_path)], capture_output=True, text=True,
                       timeout=400)
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout)
    # and the same figures as the result files a bench writes (benchmarks/results/)
    written = json.loads((tmp_path / "bench_loop.json").read_text())["figures"]
    assert written["missed_steps"] == r["missed_steps"]
    assert written["baseline"]["steps"] == r["baseline"]["steps"] == 3000
    assert "| missed steps |" in (tmp_path / "bench_loop.md").read_text()
    for variant in (r, r["baseline"]):
        assert KEYS <= set(variant)
        assert set(variant["rate_hz"]) == {"state", "command"}
        for k in ("period_ms", "latency_ms"):
            assert set(variant[k]) == {"p50", "p99", "p999", "max"}
        assert variant["steps"] == 3000           # the plant ran the whole drive
        assert variant["rate_hz"]["state"] > 0
        for name, proc in variant["processes"].items():
            assert set(proc) == {"cpu_percent", "rss_mb"} and proc["rss_mb"] > 10
    assert {"seat_sim", "lqr_controller", "recorder", "comfort_monitor",
            "road_profile"} <= set(r["processes"])


def test_bench_rejects_a_too_short_duration():
    p = subprocess.run([sys.executable, "-m", "seatstack.cli", "bench", "--duration", "0.5"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--duration must be >= 2 s" in p.stderr


def test_the_baseline_plant_stopped_before_its_end_still_writes_its_record(tmp_path):
    """The naive plant stopped by SIGINT before its drive's end (as the bench's launcher
    stops a baseline that its time limit cut short): it exits 0 and writes its per-step
    record of what it did, so the bench reports the baseline instead of failing. Alone it
    has no road and no controller, so it took no step, and the record says so."""
    import os
    import signal
    import time

    import numpy as np
    from conftest import ros_env
    timing = tmp_path / "timing.npz"
    p = subprocess.Popen([sys.executable, "-m", "seatstack.bench.naive", "sim", "600",
                          str(timing)], env=ros_env(), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        time.sleep(8.0)                  # imports, then its 1 kHz timer waits for a road
        os.killpg(p.pid, signal.SIGINT)
        out = p.communicate(timeout=60)[0]
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, out[-2000:]
    rec = np.load(timing)
    assert int(rec["steps"]) == -1 and int(rec["published"]) == 0
    assert rec["wake_ns"].shape == (600_002,) and not rec["wake_ns"].any()

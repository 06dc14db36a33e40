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

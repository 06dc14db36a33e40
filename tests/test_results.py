"""Benchmark result files (seat_common.results): what a benchmark writes is read back."""
from __future__ import annotations

import json
import math

import pytest

from seat_common.results import markdown_table, write_results


def test_results_are_json_and_a_markdown_table(tmp_path):
    figures = {"p50_ms": 0.25, "p99_ms": float("nan"), "per_node": {"sim": 17.5}}
    rows = [{"node": "sim", "cpu %": 17.46}, {"node": "controller", "cpu %": 9.0}]
    js, md = write_results("bench_x", figures, rows, title="CPU per node", notes="Normal: x.",
                           out_dir=tmp_path, argv=["bench_x.py", "--duration", "20"],
                           commit_id="abc123")
    data = json.loads(js.read_text())
    assert data["benchmark"] == "bench_x" and data["commit"] == "abc123"
    assert data["command"] == "bench_x.py --duration 20"
    assert data["figures"] == {"p50_ms": 0.25, "p99_ms": None, "per_node": {"sim": 17.5}}
    assert data["machine"]["cpus"] >= 1 and data["date"].endswith("Z")
    text = md.read_text()
    assert text.startswith("# CPU per node\n")
    assert "| node | cpu % |\n|---|---|\n| sim | 17.46 |\n| controller | 9 |" in text
    assert "Normal: x." in text and "(bench_x.json)" in text


def test_table_of_nothing_is_empty_and_bad_names_are_refused(tmp_path):
    assert markdown_table([]) == ""
    assert markdown_table([{"a": math.inf}]).endswith("| - |")
    with pytest.raises(ValueError, match="plain file stem"):
        write_results("../x", {}, out_dir=tmp_path, commit_id="x")

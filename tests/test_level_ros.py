"""The road-level reference in the real graph: a lockstep drive over a 5 cm step (the default
LQR) equals the offline engine to round-off, and its command lets go of the new level as
offline (tests/test_level.py holds every controller offline)."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from seat_analysis.extract import load_run
from seat_study.engine import run_scenario
from seat_study.level import (MEAN_STROKE_MAX_M, MEAN_U_MAX, RISE_EVENTS, RISE_SPEED_KMH,
                                   rise_scenario)

pytestmark = pytest.mark.ros

LABEL = "step 5 cm"


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    sc = rise_scenario("lqr", LABEL)
    d = tmp_path_factory.mktemp("level") / "run"
    p = subprocess.run([sys.executable, "-m", "seatstack.cli", "run", "--quiet", "--bag",
                        str(d), "--road", "A", "--speed", f"{RISE_SPEED_KMH:g}", "--seed", "0",
                        "--duration", f"{sc.duration_s:g}", "--road-event", "step:h=0.05@50",
                        "--lockstep", "--no-rt"], capture_output=True, text=True,
                       timeout=900, env=dict(os.environ))
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    return sc, load_run(d)


def test_the_graph_over_a_step_equals_the_offline_engine(drive):
    sc, run = drive
    ref = run_scenario(sc)
    n = int(round(sc.duration_s * 1000))
    assert len(run.applied_age) == n and np.all(run.applied_age == 0)
    scale = np.max(np.abs(ref.trajectory.x), axis=0)
    assert len(run.x) >= n
    assert np.max(np.abs(run.x[:n] - ref.trajectory.x) / scale) <= 1e-9
    np.testing.assert_allclose(run.applied_u, ref.trajectory.u[:n], rtol=0, atol=1e-12)


def test_the_graph_lets_go_of_the_new_level(drive):
    sc, run = drive
    t0, t1 = RISE_EVENTS[LABEL][1]
    k = (run.applied_stamp_ns - run.applied_stamp_ns[0]) // 1_000_000
    win = (k >= round(t0 * 1000)) & (k < round(t1 * 1000))
    assert win.sum() == round((t1 - t0) * 1000)
    mean_u = float(np.mean(run.applied_u[win]))
    ks = (run.state_stamp_ns - run.state_stamp_ns[0]) // 1_000_000
    ws = (ks >= round(t0 * 1000)) & (ks < round(t1 * 1000))
    stroke = float(np.mean(run.x[ws, 0] - run.x[ws, 2]))
    print(f"\ngraph, lockstep, {LABEL}: mean u {mean_u:+.4f}, stroke {stroke * 1e3:+.3f} mm")
    assert abs(mean_u) < MEAN_U_MAX and abs(stroke) < MEAN_STROKE_MAX_M

"""Offline engine and study: kernel vs a plain second implementation, outputs, bad input."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from seat_control.closed_loop import simulate, simulate_reference_python
from seat_control.controllers import make_controller
from seat_study.engine import Scenario, road_samples, run_scenario
from seat_sim import TABLE1, discretize

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]


@pytest.mark.parametrize("name", ["passive", "lqr", "lqr-paper", "skyhook"])
def test_compiled_closed_loop_equals_plain_python_reference(name):
    zeta = road_samples(Scenario(road_class="D", speed_kmh=60, distance_m=60))
    m = discretize(TABLE1, 1e-3)
    law = make_controller(name, level_corner_hz=0.0)      # the reference: absolute state
    a = simulate(m, law, zeta)
    b = simulate_reference_python(m, law, zeta)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.accel, b.accel, rtol=1e-9, atol=1e-10)
    if name != "passive":
        assert np.max(np.abs(a.u)) > 0.1


def test_saturation_is_active_on_the_d_road():
    r = run_scenario(Scenario(road_class="D", speed_kmh=60, controller="lqr"))
    assert r.summary["u_max_abs"] == 1.0            # the paper: "reached saturation values"
    assert abs(r.summary["fa_max_abs"]) <= TABLE1.ka + 1e-9


def test_passive_response_matches_frequency_domain_prediction():
    # Independent check of the whole chain: for the linear passive plant the variance of
    # the seat acceleration equals the integral of |H(f)|^2 * S_zeta(f), where S_zeta is the
    # road's temporal PSD (eq. 23 at speed v). Compare over several long roads.
    import control
    from road_profile.iso8608 import road_class
    from seat_sim import continuous_model
    v = 80 / 3.6
    ss = continuous_model(TABLE1)
    sys6 = control.ss(ss.A[:6, :6], ss.H[:6], ss.C[2:3, :6], 0)
    f = np.linspace(0.011 * v, 2.83 * v, 20000)
    H = np.abs(control.frequency_response(sys6, 2 * np.pi * f).magnitude.ravel())
    s_time = road_class("B").psd_m3(f / v) / v          # m^2/Hz
    var_pred = np.trapezoid(H**2 * s_time, f)
    accs = []
    for seed in range(6):
        r = run_scenario(Scenario(road_class="B", speed_kmh=80, distance_m=1000, seed=seed,
                                  controller="passive"))
        accs.append(np.var(r.trajectory.accel[2000:]))
    assert np.mean(accs) == pytest.approx(var_pred, rel=0.12)


@pytest.mark.slow
def test_study_cli_writes_results_json(tmp_path):
    out = tmp_path / "study"
    p = subprocess.run([*SEATSTACK, "study", "--out", str(out), "--classes", "B,D",
                        "--distance", "100", "--seeds", "0,1", "--no-figures", "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    doc = json.loads((out / "results.json").read_text())
    runs = doc["runs"]
    # B has 4 speeds and D has 2 in the paper; x 2 seeds x (passive, active)
    assert len(runs) == (4 + 2) * 2 * 2
    keys = {"road_class", "speed_kmh", "suspension", "controller", "seed", "distance_m",
            "aw_rms", "z1_rms", "z1dot_rms", "u_max_abs", "fa_max_abs", "tyre_force_min",
            "comfort"}
    for r in runs:
        assert keys <= set(r)
        assert r["distance_m"] == pytest.approx(100, abs=0.05)
    by = {(r["road_class"], r["speed_kmh"], r["suspension"], r["seed"]): r for r in runs}
    for (c, v, s, seed), r in by.items():
        if s == "passive":
            assert by[(c, v, "active", seed)]["aw_rms"] < r["aw_rms"]   # active helps
            assert r["u_max_abs"] == 0.0
    assert len(doc["wear_sweep"]) > 0 and len(doc["mass_sweep"]) > 0
    assert (out / "summary.md").exists() and (out / "results.csv").exists()


@pytest.mark.parametrize("args,match", [
    (["--classes", "Z"], "unknown road class 'Z'"),
    (["--speeds", "-5"], "--speeds must be > 0"),
    (["--distance", "0"], "--distance must be > 0"),
    (["--controller", "pdi"], "--controller must be one of"),
    (["--seeds", "x"], "--seeds"),
    (["--compare", "lqr,pdi"],
     "--compare: unknown controller 'pdi'; choose from lqr, lqr-paper, mpc, pid"),
])
@pytest.mark.slow
def test_study_bad_input_is_one_line_error(tmp_path, args, match):
    p = subprocess.run([*SEATSTACK, "study", "--out", str(tmp_path / "o"), "--quiet",
                        "--no-figures", *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ERROR:") and match in lines[0], p.stderr


@pytest.mark.slow
def test_gains_json(tmp_path):
    p = subprocess.run([*SEATSTACK, "gains", "--json"], capture_output=True, text=True,
                       timeout=60)
    doc = json.loads(p.stdout)
    assert len(doc["K"]) == 7 and len(doc["K_paper"]) == 7
    assert doc["K_paper"][0] == -15.4637
    assert all(re < 0 for re, _ in doc["poles"]) and len(doc["poles"]) == 7


@pytest.mark.slow
def test_study_estimation_comparison(tmp_path):
    out = tmp_path / "s"
    p = subprocess.run([*SEATSTACK, "study", "--out", str(out), "--classes", "B", "--distance",
                        "80", "--no-figures", "--no-sweeps", "--quiet", "--estimation"],
                       capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr
    doc = json.loads((out / "estimation" / "estimation.json").read_text())
    runs = doc["runs"] if isinstance(doc, dict) else doc
    by = {}
    for r in runs:
        by.setdefault((r["road_class"], r["speed_kmh"], r["seed"]), {})[r["variant"]] = r["aw_rms"]
    assert len(by) == 14
    ratios = [v["lqr-kf"] / v["lqr-full"] for v in by.values()]
    assert max(ratios) < 1.10            # the goal: within 10 % of full-state LQR
    assert all(v["lqr-kf"] < v["passive"] for v in by.values())

"""The MPC in the node graph: real `seatstack run` drives over a hump (real rclpy, Fast DDS).

* Lockstep (simulated time), LQR and MPC: every step waits for its answer, so the graph's
  peak stroke and a_w equal the offline engine's (the issue asks 3 %; by design they agree
  to round-off, and the states are checked to 1e-9).
* Real time, MPC: whatever the scheduler does, every command the controller sent is, by
  design, a function of the state it answers: the MPC's command for that state, or, when the
  solve overran its budget, the LQR command, flagged as such in the command itself
  (vector.y). Checked for every answer in the bag, against the offline MpcLaw on the
  recorded state.
"""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from seat_control.comfort.metrics import evaluate
from seat_analysis.extract import load_run
from seat_study.engine import Scenario, run_scenario

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
HUMP = "hump:circular:h=0.1,l=3.7@20"
SPEED = 30.0
DRIVE_S = 6.0


def _run(d, *extra):
    p = subprocess.run([*SEATSTACK, "run", "--quiet", "--no-offline", "--bag", str(d),
                        "--road", "B", "--speed", str(SPEED), "--seed", "2", "--duration",
                        str(DRIVE_S), "--road-event", HUMP, *extra], capture_output=True,
                       text=True, timeout=600, env=dict(os.environ))
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    return load_run(d)


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    out = {}
    for name, extra in (("lqr", ("--controller", "lqr", "--lockstep")),
                        ("mpc", ("--controller", "mpc", "--lockstep")),
                        # real time, on absolute heights: an answer of the MPC without a
                        # road level to track is a function of its state alone
                        ("mpc-rt", ("--controller", "mpc", "--level-corner", "0"))):
        out[name] = _run(tmp_path_factory.mktemp(name) / "run", *extra)
    return out


def _mpc_diagnostics(run) -> list[dict]:
    """The controller's status values that carry the MPC's counters, in bag order."""
    return [st["values"] for _t, st in run.diagnostics
            if "lqr_controller" in st["name"] and "mpc_solves" in st["values"]]


def _offline(ctrl: str, n_steps: int):
    from road_profile.events import parse_event
    sc = Scenario(road_class="B", speed_kmh=SPEED, seed=2, controller=ctrl, distance_m=None,
                  duration_s=n_steps / 1000.0, road_events=(parse_event(HUMP),))
    return run_scenario(sc)


@pytest.mark.parametrize("ctrl", ["lqr", "mpc"])
def test_lockstep_hump_drive_equals_the_offline_engine(drives, ctrl):
    from seat_analysis.summary import uniform_accel
    run = drives[ctrl]
    assert np.all(run.applied_age == 0) and len(run.applied_age) == DRIVE_S * 1000
    ref = _offline(ctrl, len(run.state_stamp_ns))
    x_ref = ref.trajectory.x
    err = np.max(np.abs(run.x - x_ref) / np.max(np.abs(x_ref), axis=0))
    assert err <= 1e-9, err
    stroke = np.max(np.abs(run.x[:, 0] - run.x[:, 2]))
    stroke_ref = np.max(np.abs(x_ref[:, 0] - x_ref[:, 2]))
    a, missing = uniform_accel(run)
    assert missing == 0
    aw = evaluate(a, 1000.0).aw_rms
    assert stroke == pytest.approx(stroke_ref, rel=0.03)
    assert aw == pytest.approx(ref.metrics.aw_rms, rel=0.03)
    print(f"\n{ctrl} lockstep over the hump: peak stroke {stroke * 1e3:.2f} mm (offline "
          f"{stroke_ref * 1e3:.2f}), a_w {aw:.4f} (offline {ref.metrics.aw_rms:.4f}) m/s^2")
    assert not run.cmd_fallback.any()                 # lockstep: no time budget
    if ctrl == "mpc":
        diags = _mpc_diagnostics(run)
        assert diags and int(diags[-1]["mpc_solves"]) > 0
        assert all(int(d["mpc_fallbacks"]) == 0 for d in diags)    # lockstep: no budget


def test_in_real_time_every_mpc_answer_is_the_mpc_or_the_lqr_command_for_its_state(drives):
    """The command record says which law computed each answer (vector.y, docs/interfaces.md):
    an MPC answer equals the offline MPC's command for the recorded state; one flagged as a
    fallback equals the LQR command for it. Whatever the scheduler did."""
    from seat_control.controllers import feedback_command
    from seat_control.mpc import MpcLaw, design_mpc
    run = drives["mpc-rt"]
    law = MpcLaw(design_mpc())                        # offline: no time budget
    K = law.K
    state_of = {int(s): i for i, s in enumerate(run.state_stamp_ns)}
    answers = ~run.cmd_notice
    n = {False: 0, True: 0}
    for s, u, fb in zip(run.cmd_stamp_ns[answers].tolist(), run.u[answers].tolist(),
                        run.cmd_fallback[answers].tolist()):
        i = state_of.get(int(s))
        if i is None:
            continue                                  # its state not in the bag
        x = np.ascontiguousarray(run.x[i])
        if fb:
            assert u == float(feedback_command(K, x, 0.05, 0.8))
        else:
            assert u == pytest.approx(law.command(x), rel=1e-9, abs=1e-12)
        n[bool(fb)] += 1
    assert n[False] + n[True] > 0
    diag = _mpc_diagnostics(run)[-1]
    print(f"\nreal time: {n[False]} answers were the MPC's, {n[True]} the LQR fallback's "
          f"(node, at its last status: {diag['mpc_fallbacks']} fallbacks of "
          f"{diag['mpc_solves']} solves, solve p50 {diag['mpc_solve_p50_ms']} ms, p99 "
          f"{diag['mpc_solve_p99_ms']} ms, max {diag['mpc_solve_max_ms']} ms)")

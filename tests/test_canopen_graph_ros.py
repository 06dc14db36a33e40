"""The graph over a CAN bus: ``seatstack run --plant canopen`` (controller, CANopen driver
node, CAN hub and emulated CiA 402 drive, each its own process).

* lockstep, full state: every step applied the fresh answer, and the drive (states and
  applied commands) equals the offline engine to round-off, with the one quantisation the
  bus adds on the command: the target torque 0x6071 is an integer per mille of the rated
  torque 0x6076 (the reference below applies it to the offline law's command, from the
  EDS values); the accelerometers, REAL32 objects, to their float32 rounding;
* the recorded states re-simulate exactly from /seat/applied on the drive's road;
* the bus log (RUN/bus.asc) opens with python-can's reader; it holds every frame the hub
  forwarded, and the host's own frames in it are the driver's transmit counter exactly;
* the drive's own record (RUN/logs/drive.json) is /seat/applied, step by step;
* --no-state with the Kalman estimator: no absolute position on the bus or in the bag, and
  the filter drives the seat as the offline filter does, to the rounding of the bus's
  REAL32 accelerometers and 100 nm position increments (0x2111).
"""
from __future__ import annotations

import collections
import json
import os
import re
import subprocess
import sys

import can
import canopen
import numpy as np
import pytest

from seat_analysis.extract import load_run
from seat_analysis.resim import resimulate
from seat_analysis.summary import uniform_accel
from seat_canopen.drive import EDS_PATH
from seat_common.interfaces import APPLIED_FRESH
from seat_control.closed_loop import simulate_stepwise
from seat_control.comfort import evaluate
from seat_sim.params import TABLE1
from seat_study.engine import Scenario, _model, controller_for, road_samples, run_scenario

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
DRIVE_S = 3.0
SC = dict(road_class="B", speed_kmh=100.0, seed=2)
HOST_IDS = {0x000, 0x080, 0x203, 0x603, 0x77F}    # NMT, SYNC, RPDO 1, SDO request, heartbeat


def _run(tmp_path_factory, name: str, *extra: str):
    d = tmp_path_factory.mktemp(name) / "run"
    p = subprocess.run([*SEATSTACK, "run", "--quiet", "--no-rt", "--plant", "canopen",
                        "--lockstep", "--bag", str(d), "--road", SC["road_class"],
                        "--speed", str(SC["speed_kmh"]), "--seed", str(SC["seed"]),
                        "--duration", str(DRIVE_S), *extra],
                       capture_output=True, text=True, timeout=600, env=dict(os.environ))
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return d, load_run(d)


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    return _run(tmp_path_factory, "canopen_full")


@pytest.fixture(scope="module")
def no_state(tmp_path_factory):
    return _run(tmp_path_factory, "canopen_kalman", "--no-state", "--estimator", "kalman")


class _PerMille:
    """The offline law's command through RPDO 1: per mille of the rated torque (as the
    driver computes it), back to u with the drive's factor."""

    def __init__(self, law) -> None:
        od = canopen.import_od(EDS_PATH)
        self.law = law
        self.rated_n = od[0x6076].default * 1e-3
        self.limit = od[0x6072].default
        self.to_u = self.rated_n * 1e-3 / TABLE1.ka

    def reset(self) -> None:
        self.law.reset()

    def command(self, x) -> float:
        u = max(-1.0, min(1.0, self.law.command(x)))
        pm = int(round(u * TABLE1.ka / self.rated_n * 1e3))
        return max(-self.limit, min(self.limit, pm)) * self.to_u


def _scenario(n: int) -> Scenario:
    return Scenario(**SC, controller="lqr", distance_m=None, duration_s=n / 1000.0)


def test_lockstep_over_the_bus_equals_the_offline_engine(full):
    run_dir, d = full
    n = int(DRIVE_S * 1000)
    assert len(d.applied_u) == n and np.all(d.applied_why == APPLIED_FRESH)
    assert np.all(d.applied_age == 0)
    sc = _scenario(len(d.state_stamp_ns))
    zeta = road_samples(sc)
    ref = simulate_stepwise(_model(sc.plant, sc.dt_s), _PerMille(controller_for(sc)), zeta,
                            x0=d.x[0].copy())
    scale = np.max(np.abs(ref.x), axis=0)
    err = float(np.max(np.abs(d.x - ref.x) / scale))
    assert err <= 1e-9, err
    np.testing.assert_allclose(d.applied_u, ref.u[:n], rtol=0, atol=1e-12)
    a, missing = uniform_accel(d)
    assert missing == 0
    # the accelerometers are REAL32 objects (0x2120, with gravity): that rounding, no more
    np.testing.assert_allclose(a[:n], ref.accel[:n], rtol=0, atol=2 * 2.0 ** -23 * 16)
    aw = evaluate(a, 1000.0).aw_rms
    assert aw == pytest.approx(evaluate(ref.accel, 1000.0).aw_rms, rel=1e-6)
    # and the quantisation is small: the unquantised offline drive is within 0.1 %
    off = run_scenario(sc).metrics.aw_rms
    print(f"\na_w over the bus (lockstep) {aw:.6f} m/s^2, offline per-mille reference "
          f"{evaluate(ref.accel, 1000.0).aw_rms:.6f}, offline unquantised {off:.6f}")
    assert aw == pytest.approx(off, rel=1e-3)


def test_recorded_states_resimulate_exactly_from_the_applied_record(full):
    _run_dir, d = full
    sc = _scenario(len(d.state_stamp_ns))
    r = resimulate(d, road_samples(sc), TABLE1)
    assert r.steps == r.steps_total == int(DRIVE_S * 1000) and r.segments == 1
    assert r.max_rel_error <= 1e-12, r.max_rel_error


def test_the_drives_own_record_is_the_applied_record(full):
    run_dir, d = full
    rec = json.loads((run_dir / "logs" / "drive.json").read_text())
    u = np.asarray(rec["u"])
    n = len(d.applied_u)
    assert len(u) >= n
    np.testing.assert_array_equal(u[:n], d.applied_u)
    assert rec["counters"]["rpdo_bad_length"] == 0 and rec["counters"]["emcy_tx"] <= 1


def test_the_bus_log_opens_with_python_can_and_matches_the_counters(full):
    run_dir, _d = full
    frames = [m for m in can.LogReader(str(run_dir / "bus.asc")) if not m.is_error_frame]
    hub = json.loads((run_dir / "logs" / "hub_summary.json").read_text())
    assert len(frames) == hub["frames_logged"] == sum(c["frames_in"]
                                                      for c in hub["client_frames"])
    by_id = collections.Counter(m.arbitration_id for m in frames)
    log = (run_dir / "logs" / "seat_canopen.log").read_text()
    m = re.search(r"bus closed: (\d+) frames sent, (\d+) received; (.*)", log)
    assert m, "the driver's final counters"
    tx, rx = int(m.group(1)), int(m.group(2))
    link = dict(kv.split("=") for kv in m.group(3).split(", "))
    assert sum(by_id[i] for i in HOST_IDS) == tx
    assert by_id[0x080] == int(link["syncs"])
    host = [c for c in hub["client_frames"] if c["frames_in"] == tx]
    assert len(host) == 1
    # what the host read: at most what the hub handed its socket (the rest was still in
    # flight when it closed)
    assert rx <= host[0]["frames_out"] and rx > 0.95 * host[0]["frames_out"]
    # 1 SYNC, 1 RPDO and 11 TPDOs per cycle: the TPDO sets of the drive match the SYNCs
    assert abs(by_id[0x183] - by_id[0x080]) <= 2
    ts = [f.timestamp for f in frames]
    assert ts == sorted(ts)


def test_no_state_and_kalman_drive_from_the_bus_signals_alone(no_state):
    from seat_study.estimation import estimated_drive
    run_dir, d = no_state
    n = int(DRIVE_S * 1000)
    assert "/seat/stroke" in d.topics and "/bus/tyre_force" not in d.topics
    assert np.all(np.isnan(d.x[:, [0, 2, 4]]))
    assert len(d.applied_u) == n and np.all(d.applied_why == APPLIED_FRESH)
    frames = collections.Counter(m.arbitration_id
                                 for m in can.LogReader(str(run_dir / "bus.asc")))
    assert frames[0x1C3] == 0 and frames[0x503] == 0, "state block TPDOs on the bus"
    ref = estimated_drive(_scenario(len(d.state_stamp_ns)))
    u_ref = np.asarray(ref.u)[:n]
    assert np.max(np.abs(d.applied_u - u_ref)) <= 2e-3 * np.max(np.abs(u_ref))
    a, missing = uniform_accel(d)
    assert missing == 0
    aw, off = evaluate(a[:n], 1000.0).aw_rms, evaluate(ref.accel, 1000.0).aw_rms
    print(f"\na_w over the bus (--no-state, Kalman, lockstep) {aw:.6f} m/s^2; offline "
          f"filter {off:.6f}")
    assert aw == pytest.approx(off, rel=2e-3)


def test_an_identity_mismatch_stops_the_run_in_one_line_with_no_process_left(tmp_path):
    import psutil
    params = tmp_path / "p.yaml"
    params.write_text("seat_canopen:\n  ros__parameters:\n    product_code: 4660\n")
    d = tmp_path / "run"
    p = subprocess.run([*SEATSTACK, "run", "--quiet", "--no-rt", "--plant", "canopen",
                        "--duration", "2", "--params", str(params), "--bag", str(d)],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert p.returncode != 0
    err = [ln for ln in (p.stdout + p.stderr).splitlines() if ln.startswith("ERROR:")]
    assert len(err) == 1 and "identity mismatch, 0x1018 product_code is 0x00005EA7, " \
        "expected 0x00001234" in err[0], p.stdout[-2000:] + p.stderr[-2000:]
    left = [q for q in psutil.process_iter(["cmdline"])
            if any(str(d) in a for a in (q.info["cmdline"] or []))]
    assert not left, [q.info["cmdline"] for q in left]

"""The node graph as separate real processes on an isolated ROS domain (conftest.py).

Each drive is started with the real `seatstack run` launcher (rclpy + Fast DDS, no mocks),
recorded to MCAP by the recorder node, and checked from the bag.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_line

from seat_control.comfort import evaluate
from seat_sim.params import GRAVITY_M_S2, TABLE1
from seat_analysis.extract import load_run
from seat_study.engine import Scenario, run_scenario
from seat_analysis.summary import uniform_accel

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
DRIVE_S = 5.0


def _run(tmp: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*SEATSTACK, "run", "--quiet", "--bag", str(tmp), *args],
                          capture_output=True, text=True, timeout=timeout, env=dict(os.environ))


def _leftovers(marker: str) -> list[str]:
    # -ww: without it ps cuts the lines at 80 columns under pytest, before the path
    out = subprocess.run(["ps", "-ww", "-eo", "pid,args"], capture_output=True,
                         text=True).stdout
    return [line for line in out.splitlines() if marker in line and "ps -ww" not in line]


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """The B road at 100 km/h, seed 3: passive and LQR in real time (the default, with the
    real-time profile where permitted), the LQR on absolute heights in real time (a law
    without memory: its answer to a state is a function of that state alone), and LQR in
    lockstep (simulated time)."""
    out = {}
    for name, ctrl, extra in (("passive", "passive", ()), ("lqr", "lqr", ()),
                              ("lqr-abs", "lqr", ("--level-corner", "0")),
                              ("lockstep", "lqr", ("--lockstep",))):
        d = tmp_path_factory.mktemp(f"run_{name}") / "run"
        p = _run(d, "--road", "B", "--speed", "100", "--seed", "3", "--controller", ctrl,
                 "--duration", str(DRIVE_S), *extra, timeout=300)
        out[name] = (d, p)
    return out


def _ages(run) -> np.ndarray:
    """Per step, the age of the command the plant applied (-1: u = 0), from its record."""
    from seat_common.interfaces import APPLIED_FRESH, APPLIED_HELD, APPLIED_REFUSED
    held = np.isin(run.applied_why, (APPLIED_FRESH, APPLIED_HELD, APPLIED_REFUSED))
    return np.where(held, run.applied_age, -1).astype(np.int64)


def _ideal(run, ctrl: str):
    """The offline engine's ideal loop over the same drive (every command fresh)."""
    sc = Scenario(road_class="B", speed_kmh=100, seed=3, controller=ctrl, distance_m=None,
                  duration_s=len(run.state_stamp_ns) / 1000.0)
    return run_scenario(sc)


ALL = ["passive", "lqr", "lockstep"]


@pytest.mark.parametrize("name", ALL)
def test_run_exits_cleanly_and_leaves_no_process(drives, name):
    d, p = drives[name]
    assert p.returncode == 0, p.stdout + p.stderr
    assert "comfort summary" in p.stdout
    assert "physics re-simulated from the record: max relative error" in p.stdout
    assert _leftovers(str(d)) == []


@pytest.mark.parametrize("name", ALL)
def test_topics_types_and_rates(drives, name):
    d, _ = drives[name]
    run = load_run(d)
    expected = {
        "/seat/imu": "sensor_msgs/msg/Imu",
        "/seat/state": "sensor_msgs/msg/JointState",
        "/seat/actuator_cmd": "geometry_msgs/msg/Vector3Stamped",
        "/seat/applied": "geometry_msgs/msg/Vector3Stamped",
        "/bus/tyre_force": "geometry_msgs/msg/WrenchStamped",
        "/road/profile": "trajectory_msgs/msg/JointTrajectory",
        "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
        "/comfort/aw_rms": "std_msgs/msg/Float64",
        "/comfort/running_rms": "std_msgs/msg/Float64",
        "/comfort/vdv": "std_msgs/msg/Float64",
    }
    for topic, ty in expected.items():
        assert run.topics.get(topic) == ty, (topic, run.topics)
    # the plant's own counters: every step published its sample (an overrun's late), but
    # those a bounded catch-up skipped, which it counted
    sim = run.last_diagnostic("seat_sim")["values"]
    published = int(sim["published"])
    assert int(sim["steps"]) == DRIVE_S * 1000
    assert published + int(sim["samples_skipped"]) == int(sim["steps"]) + 1
    # what the bag holds lies on the plant's grid: strictly increasing multiples of 1 ms,
    # within the drive, the record (/seat/applied) on the same stamps
    ds = np.diff(run.state_stamp_ns)
    assert np.all(ds > 0) and np.all(ds % 1_000_000 == 0)
    steps = int(sim["steps"])
    assert (run.state_stamp_ns[-1] - run.state_stamp_ns[0]) // 1_000_000 <= steps
    assert len(run.imu_t) <= published and len(run.state_stamp_ns) <= published
    assert np.isin(run.applied_stamp_ns, run.state_stamp_ns).any()
    kept = len(run.state_stamp_ns) / published
    print(f"\n{name}: the bag holds {100 * kept:.2f} % of the states the plant published")
    if name == "lockstep":
        # lockstep: the plant let its reliable readers catch up every 250 steps, so the
        # bag holds every sample (in real time that depends on the recorder keeping up, a
        # figure printed above and measured by `seatstack bench`)
        assert int(sim["samples_skipped"]) == 0           # lockstep never overruns
        assert len(run.state_stamp_ns) == published and np.all(ds == 1_000_000)
        assert len(run.imu_t) == published
        assert np.array_equal(run.applied_stamp_ns, run.state_stamp_ns[:-1])
    # IMU follows REP 145 (gravity included) in the seat frame
    assert run.imu_frame == "seat_link"
    assert np.mean(run.accel) == pytest.approx(GRAVITY_M_S2, abs=0.05)


@pytest.mark.parametrize("name", ALL)
def test_commands_are_in_range_and_stamped_from_states(drives, name):
    d, _ = drives[name]
    run = load_run(d)
    from seat_common.interfaces import APPLIED_FRESH
    assert np.all(np.abs(run.u) <= 1.0) and np.all(np.abs(run.applied_u) <= 1.0)
    # each command's stamp is the stamp of a state sample (the contract): on the plant's
    # grid, within the drive (lockstep: a state the bag holds, since it holds them all)
    rel = run.cmd_stamp_ns - run.state_stamp_ns[0]
    assert np.all(rel % 1_000_000 == 0) and np.all(run.cmd_stamp_ns <= run.state_stamp_ns[-1])
    assert np.all(rel >= -1_000_000 * DRIVE_S * 1000)
    if name == "lockstep":
        assert np.isin(run.cmd_stamp_ns, run.state_stamp_ns).all()
    # every command the plant applied fresh is, where the bag holds it, the command the
    # controller sent for that state, with that value (lockstep: every one is in the bag)
    fresh = run.applied_why == APPLIED_FRESH
    assert fresh.any()
    answers = ~run.cmd_notice
    by_stamp = dict(zip(run.cmd_stamp_ns[answers].tolist(), run.u[answers].tolist()))
    pairs = [(by_stamp.get(s), u) for s, u in
             zip(run.applied_stamp_ns[fresh].tolist(), run.applied_u[fresh].tolist())]
    found = [(sent, u) for sent, u in pairs if sent is not None]
    assert found and all(sent == u for sent, u in found)
    if name == "lockstep":
        assert len(found) == len(pairs)
    if name == "passive":
        assert np.all(run.u == 0.0) and np.all(run.applied_u == 0.0)
    else:
        # the controller drove the seat: its answers to the road-excited states (in real
        # time how many of them the plant applied depends on the scheduling: seen, a starved
        # drive whose applied commands never exceeded 0.033; in lockstep it applied them all)
        assert np.max(np.abs(run.u)) > 0.05
        if name == "lockstep":
            assert np.max(np.abs(run.applied_u)) > 0.05


@pytest.mark.parametrize("name", ALL)
def test_physics_resimulates_exactly_from_the_plants_record(drives, name):
    """Whatever the scheduling did, the recorded states are the plant's exact response to the
    road it received and the commands it says it applied."""
    from seat_analysis.resim import plant_from_run, resimulate, road_from_bag
    d, _ = drives[name]
    run = load_run(d)
    res = resimulate(run, road_from_bag(d / "graph"), plant_from_run(d))
    assert res.steps_total == DRIVE_S * 1000 and res.steps > 0
    assert res.max_rel_error <= 1e-9, res


@pytest.mark.parametrize("name", ["lqr-abs", "lockstep"])
def test_controller_law_replays_exactly_from_the_record(drives, name):
    """Every command the plant applied is the LQR law of the state it was computed from
    (k - age), and the closed loop with those ages reproduces the drive exactly. In real
    time the law must be one without memory (absolute heights) for the answer to be a
    function of its state whatever the controller saw before; in lockstep the default law
    (on the road level it tracks) answers every state in order, so its replay is exact."""
    from seat_control.closed_loop import simulate_with_ages
    from seat_study.engine import _model, controller_for
    d, _ = drives[name]
    run = load_run(d)
    sc = Scenario(road_class="B", speed_kmh=100, seed=3, controller="lqr",
                  level_corner_hz=0.0 if name == "lqr-abs" else None)
    law = controller_for(sc)
    # states and records by step index k (from the stamps: in real time the bag may lack
    # some, if the recorder fell behind; the check covers every step whose source it holds)
    t0 = int(run.state_stamp_ns[0])
    ks = (run.state_stamp_ns - t0) // 1_000_000
    x = np.full((int(ks[-1]) + 1, run.x.shape[1]), np.nan)
    x[ks] = run.x
    ka = (run.applied_stamp_ns - t0) // 1_000_000
    ages = _ages(run)
    on = (ages >= 0) & (ka - ages >= 0) & (ka - ages < len(x))
    src = np.where(on, ka - ages, 0)
    on &= np.isfinite(x[src, 0])
    assert on.any()
    if name == "lockstep":          # the law's answer to each state in order, once
        fresh = np.array([law.command(xi) for xi in x])
        want = fresh[src[on]]
        law.reset()
    else:
        want = np.array([law.command(x[i]) for i in src[on]])
    np.testing.assert_allclose(run.applied_u[on], want, rtol=0, atol=1e-12)
    assert np.all(run.applied_u[ages < 0] == 0.0)
    print(f"\n{name}: {int(on.sum())} of {len(ages)} applied commands checked against the law")
    if name != "lockstep":
        return
    # lockstep (the whole record): the closed loop with those ages reproduces the drive
    from seat_analysis.resim import road_from_bag
    assert on.sum() == len(ages)
    zeta = road_from_bag(d / "graph")[:len(run.state_stamp_ns)]
    ages_n = np.concatenate([ages, [0]])
    tr = simulate_with_ages(_model(sc.plant, 1e-3), law, zeta, ages_n, run.x[0])
    scale = np.max(np.abs(run.x), axis=0)
    assert np.max(np.abs(tr.x - run.x) / scale) <= 1e-9


def test_lockstep_equals_the_offline_engine_to_round_off(drives):
    """Simulated time: every step waits for its answer, so the graph computes exactly what
    the offline engine computes, whatever the machine's load."""
    d, _ = drives["lockstep"]
    run = load_run(d)
    assert np.all(run.applied_age == 0) and len(run.applied_age) == DRIVE_S * 1000
    ref = _ideal(run, "lqr")
    scale = np.max(np.abs(ref.trajectory.x), axis=0)
    err = np.max(np.abs(run.x - ref.trajectory.x) / scale)
    assert err <= 1e-9, err
    np.testing.assert_allclose(run.applied_u, ref.trajectory.u[:-1], rtol=0, atol=1e-12)
    a, missing = uniform_accel(run)
    assert missing == 0
    assert evaluate(a, 1000.0).aw_rms == pytest.approx(ref.metrics.aw_rms, rel=1e-9)
    # the monitor's clock was the simulated one: its final value saw every sample
    assert run.metrics["aw_rms"][1][-1] == pytest.approx(ref.metrics.aw_rms, rel=0.01)


def test_lockstep_under_a_cpu_hog_still_equals_the_offline_engine(tmp_path):
    """Lockstep's promise holds whatever the load: four busy-loop processes on two cores
    (twice the machine's cores, at normal priority), the same exact result."""
    from seatstack.bench.runner import cpu_hog
    d = tmp_path / "run"
    p = subprocess.Popen([*SEATSTACK, "run", "--quiet", "--bag", str(d), "--road", "C",
                          "--speed", "60", "--seed", "5", "--duration", "3", "--lockstep"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    hogs = []
    try:
        # the hogs start with the drive (start-up under them would only be slow)
        log = d / "logs" / "seat_sim.log"
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and p.poll() is None and not (
                log.exists() and "graph complete: stepping" in log.read_text()):
            time.sleep(0.1)
        hogs = cpu_hog(2 * (os.cpu_count() or 1), 300)
        out, _ = p.communicate(timeout=400)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out
    run = load_run(d)
    assert np.all(run.applied_age == 0) and len(run.applied_age) == 3000
    sc = Scenario(road_class="C", speed_kmh=60, seed=5, controller="lqr", distance_m=None,
                  duration_s=3.001)
    ref = run_scenario(sc).trajectory
    err = np.max(np.abs(run.x - ref.x) / np.max(np.abs(ref.x), axis=0))
    assert err <= 1e-9, err


def test_road_topic_equals_offline_road(drives):
    from road_profile.synthesis import RoadSpec, SyntheticRoad
    from road_profile.timebase import road_time_series
    from seat_analysis.resim import road_from_bag
    d, _ = drives["lqr"]
    zs = road_from_bag(d / "graph")
    ref = road_time_series(SyntheticRoad(RoadSpec("B", seed=3)), 100.0, 1e-3, len(zs))
    np.testing.assert_allclose(zs, ref, rtol=0, atol=1e-12)


def test_fail_passive_when_the_controller_dies(tmp_path, procs):
    """SIGKILL the controller mid-drive: the plant's own record shows the last command held
    for the 10 ms timeout, then u = 0 to the end; the states show Fa then decays freely.

    In lockstep, so that this holds by design whatever the load: the plant waits up to
    lockstep_wait_s for the answer that never comes, then steps on in simulated time,
    exactly as in real time with no command (the real-time kills: tests/test_faults_ros.py)."""
    from seat_common.interfaces import APPLIED_FRESH, APPLIED_HELD, APPLIED_PASSIVE
    from seatstack.launch.graph import RunOptions, build_params, write_params
    # (20 s of simulated time: lockstep may run faster than real time, and the kill comes
    # after 2 s of wall time)
    opt = RunOptions(road="C", speed_kmh=60, controller="lqr", duration_s=20.0, seed=1,
                     lockstep=True)
    params = build_params(opt)
    params["recorder"]["ros__parameters"]["bag_dir"] = str(tmp_path / "graph")
    params["comfort_monitor"]["ros__parameters"]["bag_dir"] = ""
    params["seat_sim"]["ros__parameters"]["min_subscribers"] = 1   # no monitor in this test
    pf = write_params(params, tmp_path / "params.yaml")
    common = ["--ros-args", "--params-file", str(pf)]
    rec = procs.python("-m", "seat_telemetry.nodes.recorder_node", *common)
    ctl = procs.python("-m", "seat_control.nodes.controller_node", *common)
    procs.python("-m", "road_profile.nodes.road_node", *common)
    # readiness from the nodes' own log lines, not fixed sleeps: on a loaded machine the
    # imports alone can take seconds, and a plant that starts before the controller exists
    # drives passive from its first step (nothing to test then)
    wait_line(ctl, "controller lqr: K =", 90)
    sim = procs.python("-m", "seat_sim.nodes.sim_node", *common)
    wait_line(sim, "graph complete: stepping", 90)
    time.sleep(2.0)                      # some controlled driving
    ctl.kill()
    assert sim.wait(timeout=180) == 0
    rec.send_signal(2)
    assert rec.wait(timeout=30) == 0
    run = load_run(tmp_path)
    why, age = run.applied_why, run.applied_age
    assert len(why) == len(run.state_stamp_ns) - 1        # the record covers every step
    fresh = np.flatnonzero(why == APPLIED_FRESH)
    assert len(fresh) > 0, "the controller never drove the plant"
    last = int(fresh[-1])
    # after the last fresh command: held while the newest command received (perhaps a late
    # answer to a later state) is younger than the 10-step timeout, then passive from the
    # step where it reaches it, to the end of the drive
    tail_why, tail_age = why[last + 1:], age[last + 1:]
    n_held = int(np.argmax(tail_why != APPLIED_HELD))
    assert n_held == 9 and np.array_equal(tail_age[:n_held], np.arange(1, 10)), tail_age[:11]
    assert tail_age[n_held] == 10, tail_age[:n_held + 1]
    assert np.all(tail_why[n_held:] == APPLIED_PASSIVE) and len(tail_why) - n_held > 1000
    assert np.all(run.applied_u[last + 1 + n_held:] == 0.0)
    # the physics: with u = 0 the actuator force decays as Fa[k+1] = a Fa[k] from there on
    k0 = last + 1 + n_held
    fa = run.x[:, 6]
    a = np.exp(-1e-3 / TABLE1.Ta)
    np.testing.assert_allclose(fa[k0 + 1:k0 + 200], a * fa[k0:k0 + 199], rtol=1e-9, atol=1e-12)
    diag = [st for _t, st in run.diagnostics if st["name"].endswith("seat_sim")
            and st["level"] == 2]
    assert any("stale command" in st["message"] for st in diag)
    # the wait for the dead controller's answer timed out once, and the drive went on
    assert int(run.last_diagnostic("seat_sim")["values"]["lockstep_timeouts"]) == 1


@pytest.mark.parametrize("args,match", [
    (["--speed", "-5"], "--speed must be a finite number > 0 km/h"),
    (["--road", "Q"], "unknown road class 'Q'"),
    (["--controller", "pdi"], "--controller must be one of"),
    (["--duration", "0"], "--duration must be a finite number > 0"),
    (["--params", "/nonexistent/p.yaml"], "params file '/nonexistent/p.yaml' does not exist"),
])
def test_bad_run_input_is_refused_before_anything_starts(tmp_path, args, match):
    p = _run(tmp_path / "r", *args, timeout=60)
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ERROR:") and match in err[0], p.stderr
    assert not (tmp_path / "r").exists()


def test_unknown_and_invalid_params_file_keys_are_errors(tmp_path):
    pf = tmp_path / "p.yaml"
    pf.write_text("seat_sim:\n  ros__parameters:\n    m_1: 90.0\n")
    p = _run(tmp_path / "r1", "--params", str(pf), timeout=60)
    assert p.returncode == 2 and "unknown parameter 'm_1' for node seat_sim" in p.stderr
    pf.write_text("/**:\n  ros__parameters:\n    Ta: 0.0\n")
    p = _run(tmp_path / "r2", "--params", str(pf), timeout=60)
    assert p.returncode == 2 and "parameter Ta" in p.stderr and "> 0" in p.stderr
    pf.write_text("lqr_controller:\n  ros__parameters:\n    K: [1.0, 2.0]\n")
    p = _run(tmp_path / "r3", "--params", str(pf), timeout=60)
    assert p.returncode == 2 and "parameter K must have 7 values" in p.stderr


def test_unwritable_bag_directory(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "x").write_text("data")
    p = _run(ro, timeout=60)
    assert p.returncode == 2 and "already exists and is not empty" in p.stderr
    assert (ro / "x").read_text() == "data"
    p = _run(Path("/proc/seatstack_test_bag"), timeout=60)
    assert p.returncode == 2 and "is not writable" in p.stderr


def test_node_refuses_unknown_params_file_key_itself(tmp_path, procs):
    """`ros2 run ... --params-file` path: the node itself refuses an undeclared key."""
    pf = tmp_path / "p.yaml"
    pf.write_text("seat_sim:\n  ros__parameters:\n    dration_s: 3.0\n")
    p = procs.python("-m", "seat_sim.nodes.sim_node", "--ros-args", "--params-file", str(pf))
    assert p.wait(timeout=60) == 2
    err = p.stderr.read()
    assert "unknown parameter 'dration_s'" in err and "Traceback" not in err

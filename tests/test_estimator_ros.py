"""The controller node with `estimator: kalman`: LQR on a Kalman estimate from the signals a
real seat measures (seat and floor accelerometers, stroke), in the running graph.

The simulator drive runs in lockstep (simulated time): every step waits for its answer, so
the graph's filter must compute exactly what the same filter computes offline, whatever the
machine's load. So does the real-seat drive (driver + emulator, both in lockstep): there the
sensors reach the filter through the protocol's float32 fields, so the agreement is to that
rounding."""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from seat_control.comfort import evaluate
from seat_analysis.extract import load_run
from seat_analysis.summary import uniform_accel

pytestmark = pytest.mark.ros


SCENARIO = dict(road="C", speed_kmh=80.0, seed=5, duration_s=5.0)


def _offline(controller: str) -> float:
    """a_w RMS of the offline engine (full state) on the graph's road."""
    from seat_study.engine import Scenario, run_scenario
    sc = Scenario(SCENARIO["road"], SCENARIO["speed_kmh"], distance_m=None,
                  duration_s=SCENARIO["duration_s"], seed=SCENARIO["seed"], controller=controller)
    return run_scenario(sc).metrics.aw_rms


def _offline_kalman_drive():
    """The same filter and gain in the offline loop, on the graph's road."""
    from seat_study.engine import Scenario
    from seat_study.estimation import estimated_drive
    sc = Scenario(SCENARIO["road"], SCENARIO["speed_kmh"], distance_m=None,
                  duration_s=SCENARIO["duration_s"], seed=SCENARIO["seed"])
    return estimated_drive(sc)


def _offline_kalman() -> float:
    """a_w RMS of the same filter and gain in the offline loop, on the graph's road."""
    return evaluate(_offline_kalman_drive().accel, 1000.0).aw_rms


@pytest.fixture(scope="module")
def kalman_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kalman")
    run = tmp / "run"
    p = subprocess.run([sys.executable, "-m", "seatstack.cli", "run", "--quiet",
                        "--estimator", "kalman", "--lockstep", "--no-rt",
                        "--bag", str(run), "--road", SCENARIO["road"], "--speed",
                        str(SCENARIO["speed_kmh"]), "--seed", str(SCENARIO["seed"]),
                        "--duration", str(SCENARIO["duration_s"])],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-1500:] + p.stderr[-1500:]
    return run, load_run(run), p.stdout


def test_kalman_estimator_runs_on_the_measurable_signals(kalman_run):
    run, d, out = kalman_run
    assert "controller lqr on a kalman estimate" in out
    assert "/bus/floor_imu" in d.topics
    assert np.all(np.abs(d.u) <= 1.0)
    # what the plant applied (its own record): the filter drove the seat
    assert np.all(np.abs(d.applied_u) <= 1.0) and np.max(np.abs(d.applied_u)) > 0.05
    log = (run / "logs" / "lqr_controller.log").read_text()
    assert "estimator: steady-state Kalman filter" in log


def test_kalman_in_the_graph_controls_as_the_offline_filter(kalman_run):
    """The node's filter in the running graph (lockstep): every command the plant applied is
    the offline filter's command for that step, and the seat's acceleration gives the
    offline a_w, both to round-off; and that reference is far below the passive seat (a
    broken filter -- wrong sensor, unit, sign or timing -- lands at or above passive). In
    real time the figure depends on the scheduling (missed deadlines: the filter predicts
    with the command it sent, which a late answer did not apply): +2.6 % on a quiet host,
    +10.8 % with 11 % hypervisor steal, a benchmark figure, not asserted here."""
    _run, d, out = kalman_run
    ref = _offline_kalman_drive()
    n = len(ref.accel)
    # every step applied the fresh answer (lockstep), and it is the offline filter's
    from seat_common.interfaces import APPLIED_FRESH
    assert np.all(d.applied_why == APPLIED_FRESH) and np.all(d.applied_age == 0)
    k = (d.applied_stamp_ns - d.state_stamp_ns[0]) // 1_000_000
    assert k.size > 0.9 * n and k.max() < n
    np.testing.assert_allclose(d.applied_u, np.asarray(ref.u)[k], rtol=0, atol=1e-12)
    # the seat's accelerometer, sample by sample (REP 145: gravity included)
    from seat_sim.params import GRAVITY_M_S2
    ki = (d.imu_stamp_ns - d.state_stamp_ns[0]) // 1_000_000
    on = ki < n
    assert on.sum() > 0.9 * n
    np.testing.assert_allclose(d.accel[on] - GRAVITY_M_S2, np.asarray(ref.accel)[ki[on]],
                               rtol=0, atol=1e-9)
    off, passive, full = evaluate(ref.accel, 1000.0).aw_rms, _offline("passive"), \
        _offline("lqr")
    a, missing = uniform_accel(d)
    aw = evaluate(a[:n], 1000.0).aw_rms
    assert missing == 0                   # lockstep: the recorder kept up, by design
    assert aw == pytest.approx(off, rel=1e-9)
    assert off < 0.8 * passive            # the reference itself is a controlled seat
    # the run's own summary puts the offline filter beside the graph (not full-state LQR)
    import re
    shown = float(re.search(r"a_w RMS \[m/s\^2\] \(monitor\)\s+\S+\s+(\S+)", out).group(1))
    assert shown == pytest.approx(off, abs=6e-5)
    print(f"\na_w RMS in the graph with estimator kalman (lockstep) {aw:.6f} m/s^2 = offline "
          f"filter {off:.6f}; full-state LQR {full:.4f}, passive {passive:.4f}")


@pytest.fixture(scope="module")
def real_seat_run(tmp_path_factory):
    """Driver + emulator sending only what a real seat measures (no plant state: seat and
    floor accelerometers, stroke, force), the controller on its Kalman estimate."""
    import signal

    from conftest import ProcessGroup
    from test_driver_ros import _key, _log, _params, _start_graph, _wait_for
    tmp = tmp_path_factory.mktemp("real_seat")
    key = _key(tmp)
    procs = ProcessGroup()
    try:
        # lockstep: the device steps once the answer to its sample arrived
        emu = procs.python("-m", "seat_hardware.emulator", "--port", "0", "--no-state",
                           "--lockstep", "--key-file", key,
                           "--road-class", SCENARIO["road"], "--seed", str(SCENARIO["seed"]),
                           "--speed", str(SCENARIO["speed_kmh"]),
                           "--duration-s", str(SCENARIO["duration_s"]),
                           stdout=_log(tmp, "emulator"), stderr=subprocess.STDOUT)
        port = int(_wait_for(tmp / "emulator.log", r"listening on udp 127\.0\.0\.1:(\d+)",
                             emu).group(1))
        topics = ["/seat/imu:sensor_msgs/msg/Imu", "/seat/state:sensor_msgs/msg/JointState",
                  "/seat/stroke:sensor_msgs/msg/JointState", "/bus/floor_imu:sensor_msgs/msg/Imu",
                  "/seat/actuator_cmd:geometry_msgs/msg/Vector3Stamped",
                  "/seat/applied:geometry_msgs/msg/Vector3Stamped",
                  "/diagnostics:diagnostic_msgs/msg/DiagnosticArray"]
        pf = _params(tmp, {"port": port, "lockstep": True, "min_subscribers": 2,
                           "key_file": key},
                     {"estimator": "kalman", "lockstep": True}, topics)
        g = _start_graph(procs, tmp, pf)
        assert g["driver"].wait(timeout=300) == 0, (tmp / "driver.log").read_text()[-2000:]
        assert emu.wait(timeout=30) == 0
        time.sleep(0.5)
        g["recorder"].send_signal(signal.SIGINT)
        assert g["recorder"].wait(timeout=20) == 0
        yield tmp, load_run(tmp)
    finally:
        procs.stop_all()


def test_a_real_seat_is_controlled_from_its_sensors_alone(real_seat_run):
    """No absolute position anywhere: /seat/state carries NaN positions, the stroke comes on
    /seat/stroke, and the Kalman controller still holds the comfort of the offline filter."""
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState
    tmp, d = real_seat_run
    assert d.topics["/seat/stroke"] == "sensor_msgs/msg/JointState"
    assert np.all(np.isnan(d.x[:, [0, 2, 4]]))          # what a real seat cannot measure
    from seat_common.interfaces import APPLIED_FRESH
    with AnyReader([tmp / "graph"]) as ar:
        con = [c for c in ar.connections if c.topic == "/seat/stroke"]
        msgs = [deserialize_message(raw, JointState) for _c, _t, raw in ar.messages(connections=con)]
    strokes = np.array([m.position[0] for m in msgs])
    forces = np.array([m.effort[0] for m in msgs])
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs])
    # one stroke sample per device sample: unique stamps on the states' grid, and where the
    # bag holds both for a stamp they are the same measurement (the actuator force of both).
    # (How many of each the bag holds is not asserted: the stroke publisher is created at
    # the handshake, so the recorder matches it some time after the state publisher)
    t0 = int(d.state_stamp_ns[0])
    assert stamps.size and np.unique(stamps).size == stamps.size
    assert np.all((stamps - t0) % 1_000_000 == 0)
    common, i_s, i_x = np.intersect1d(stamps, d.state_stamp_ns, return_indices=True)
    assert common.size > 0
    np.testing.assert_array_equal(forces[i_s], d.x[i_x, 6])
    assert np.all(np.isfinite(strokes))
    assert 1e-4 < np.std(strokes) < 0.05                # a moving seat, within the stroke
    assert np.all(np.abs(d.u) <= 1.0)
    # what the device applied (the driver's record of it): the filter drove the seat
    assert np.all(np.abs(d.applied_u) <= 1.0) and np.max(np.abs(d.applied_u)) > 0.05
    # lockstep: every step applied the fresh answer, and the bag holds the whole drive
    n = int(SCENARIO["duration_s"] * 1000)
    assert np.all(d.applied_why == APPLIED_FRESH) and len(d.applied_u) == n
    ref = _offline_kalman_drive()
    a, missing = uniform_accel(d)
    assert missing == 0
    # the same filter as offline, its sensors through float32: the same commands and the
    # same comfort to that rounding (a broken path -- a sensor, unit, sign or the timing --
    # would be off by far more, and land at or above passive)
    u_ref = np.asarray(ref.u)[:n]
    assert np.max(np.abs(d.applied_u - u_ref)) <= 1e-3 * np.max(np.abs(u_ref))
    aw, off, passive = evaluate(a[:n], 1000.0).aw_rms, evaluate(ref.accel, 1000.0).aw_rms, \
        _offline("passive")
    print(f"\na_w RMS of the real-seat path (driver + emulator --no-state --lockstep, "
          f"Kalman) {aw:.6f} m/s^2; offline filter {off:.6f}; passive {passive:.4f}")
    assert aw == pytest.approx(off, rel=1e-3)
    assert off < 0.85 * passive


def test_the_nodes_filter_is_the_estimator_object_and_a_redesign_reaches_it():
    """In this process (no graph): the node's Kalman path is a SteadyStateKalman fed by a
    MeasurementMatcher. Its commands are those of the same object stepped by hand on the same
    measurements; a redesign reaches it through set_gain (the same object, the new gain), and
    so does a change of the stroke guard; a state whose accelerometer sample did not come
    is measured with the newest one (counted)."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from seat_control.controllers import make_controller
    from seat_control.estimation import gain_on_estimate
    from seat_control.kalman import MeasurementMatcher, SteadyStateKalman
    from seat_control.lqr import PAPER_WEIGHTS, BrysonWeights
    rclpy.init(args=["test", "--ros-args", "-p", "estimator:=kalman"])
    try:
        from seat_control.nodes.controller_node import ControllerNode
        node = ControllerNode()
        try:
            kf = node.kf
            assert isinstance(kf, SteadyStateKalman)
            assert isinstance(node.kf_matcher, MeasurementMatcher)
            assert kf.stroke_limit_m == node.stroke_limit_m == 0.05
            n = kf.n_states
            np.testing.assert_array_equal(kf.K, gain_on_estimate(node.law.K, n))
            ref = SteadyStateKalman(kf.design, node.law)     # its gain and its road level
            rng = np.random.default_rng(2)

            def tick(k, imu=True):
                t = (k + 1) * 1_000_000
                a_seat, stroke, a_floor = rng.normal(size=3) * (0.5, 0.004, 0.5)
                if imu:                       # what the IMU topics would have delivered
                    node.kf_matcher.put(0, t, a_seat)
                    node.kf_matcher.put(2, t, a_floor)
                msg = JointState()
                msg.header.frame_id = node.frame_id
                msg.header.stamp.nanosec = t
                msg.position = [stroke + 0.1, 0.1, 0.05]
                msg.velocity, msg.effort = [0.0] * 3, [0.0]
                # the bytes a subscriber receives, read as the loop reads them
                u, _fb = node.rt.answer_state(node.rt.read(serialize_message(msg)))
                y = np.array([a_seat, msg.position[0] - msg.position[1], a_floor])
                return u, y

            for k in range(20):
                u, y = tick(k)
                assert u == ref.step(y)
            deltas = [0.5, 3.0]
            for d in deltas:
                assert node.set_parameters([Parameter("delta", value=d)])[0].successful
            want = make_controller("lqr", weights=BrysonWeights(
                PAPER_WEIGHTS.y_max, PAPER_WEIGHTS.alpha, deltas[-1])).K
            deadline = time.monotonic() + 60
            while not np.allclose(node.K, want, rtol=1e-9, atol=0):
                assert time.monotonic() < deadline, "no redesign"
                time.sleep(0.02)
            assert node.kf is kf
            np.testing.assert_allclose(kf.K, gain_on_estimate(want, n), rtol=1e-12, atol=0)
            ref.set_gain(want)
            assert node.set_parameters([Parameter("stroke_limit_m", value=0.02)])[0].successful
            assert kf.stroke_limit_m == 0.02
            ref.stroke_limit_m = 0.02
            for k in range(20, 40):
                u, y = tick(k)
                assert u == ref.step(y)
            # the IMU samples of this state are missing: the newest ones stand in
            newest = [node.kf_matcher.latest[i] for i in (0, 2)]
            before = node.counters["imu_unmatched"]
            u, y = tick(40, imu=False)
            y[[0, 2]] = newest
            assert u == ref.step(y)
            assert node.counters["imu_unmatched"] == before + 2
        finally:
            node.on_exit()
            node.destroy_node()
    finally:
        rclpy.try_shutdown()

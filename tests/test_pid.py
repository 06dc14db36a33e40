"""PID seat controller (seat_control.pid) against independent references: sky-hook arithmetic,
the integrator's closed-form ramp and leak, clamping anti-windup, the first-order derivative
filter, fail-passive NaN, reset, the compiled loop, and a short comfort check."""
from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import seat_control.pid as pid_mod
from seat_control.closed_loop import simulate
from seat_control.comfort.metrics import evaluate
from seat_control.controllers import make_controller, stroke_guard
from seat_control.errors import DesignError
from seat_control.pid import DEFAULT_GAINS, PidGains, PidLaw, make_pid, simulate_pid
from seat_sim.discrete import discretize
from seat_sim.kernels import plant_step
from seat_sim.model import equilibrium_state
from seat_sim.params import TABLE1
from seat_study.engine import Scenario, road_samples

KA = TABLE1.ka
DT = 1e-3
INF = math.inf


def gains(kp=0.0, ki=0.0, kd=0.0, leak_s=INF, deriv_filter_s=0.0) -> PidGains:
    return PidGains(kp, ki, kd, leak_s, deriv_filter_s)


def state(z1dot=0.0, stroke=0.0, fa=0.0) -> np.ndarray:
    """A state with seat velocity ``z1dot`` and stroke ``z1 - z2``; the floor moves with the
    seat (z2dot = z1dot), so the passive forces are k1 * stroke only."""
    return np.array([stroke, z1dot, 0.0, z1dot, 0.0, 0.0, fa])


@pytest.fixture(scope="module")
def model():
    return discretize(TABLE1, DT)


def test_interface():
    law = make_pid()
    assert law.name == "pid" and law.active is True
    assert law.dt_s == DT and law.stroke_limit_m == 0.05 and law.stroke_taper == 0.8
    assert law.gains == DEFAULT_GAINS
    assert DEFAULT_GAINS == (pid_mod.DEFAULT_KP_N_S_PER_M, pid_mod.DEFAULT_KI_N_PER_M,
                             pid_mod.DEFAULT_KD_KG, pid_mod.DEFAULT_LEAK_S,
                             pid_mod.DEFAULT_DERIV_FILTER_S)
    u = law.command(state(0.05))
    assert isinstance(u, float) and -1.0 <= u <= 1.0
    rng = np.random.default_rng(3)
    for _ in range(200):
        assert -1.0 <= law.command(rng.normal(scale=[0.05, 2, 0.05, 2, 0.05, 2, 900])) <= 1.0


def test_core_module_imports_no_ros():
    tree = ast.parse(Path(pid_mod.__file__).read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom) and n.module}
    assert not names & {"rclpy", "std_msgs", "sensor_msgs"}


def test_p_on_velocity_is_the_skyhook_state_feedback(model):
    c = 1500.0                                            # N s/m
    law = PidLaw(gains(kp=c), KA)                         # on the absolute state
    sky = make_controller("skyhook", skyhook_c=c, level_corner_hz=0.0)
    rng = np.random.default_rng(0)
    for _ in range(100):
        x = rng.normal(scale=[0.01, 0.3, 0.01, 0.3, 0.01, 0.3, 200.0])
        # independent arithmetic: u = -(c / ka) z1dot, saturated, then the stroke guard
        ref = stroke_guard(min(1.0, max(-1.0, -(c / KA) * x[1])), x[0] - x[2], 0.05, 0.8)
        assert law.command(x) == pytest.approx(ref, rel=1e-12, abs=1e-15)
        assert law.command(x) == pytest.approx(sky.command(x), rel=1e-12, abs=1e-15)
    # and over a whole drive (B road, 80 km/h, 100 m) the two closed loops agree
    z = road_samples(Scenario(road_class="B", speed_kmh=80, distance_m=100.0, seed=0,
                              controller="passive"))
    a = simulate_pid(model, law, z, equilibrium_state(z[0]))
    b = simulate(model, sky, z, equilibrium_state(z[0]))
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    # ... and so they are on the state relative to the road level (the defaults)
    from seat_control.level import LevelReference
    law = PidLaw(gains(kp=c), KA, level=LevelReference())
    sky = make_controller("skyhook", skyhook_c=c)
    a = simulate_pid(model, law, z, equilibrium_state(z[0]))
    b = simulate(model, sky, z, equilibrium_state(z[0]))
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
    assert np.max(np.abs(a.u - simulate(model, make_controller(
        "skyhook", skyhook_c=c, level_corner_hz=0.0), z, equilibrium_state(z[0])).u)) > 1e-4


def test_integrator_step_response_is_the_ramp_until_it_clamps():
    ki, v = 20000.0, 0.01                                 # N/m ; seat sinking at 0.01 m/s
    law = PidLaw(gains(ki=ki), KA)
    x = state(-v)                                         # error e = -z1dot = +v
    u = np.array([law.command(x) for _ in range(6000)])
    ramp = ki * DT * v * np.arange(6000) / KA             # u[k] = Ki k dt e / ka
    k_sat = int(np.argmax(ramp > 1.0))                    # first step past the limit
    assert 100 < k_sat < 5000
    np.testing.assert_allclose(u[:k_sat], ramp[:k_sat], rtol=1e-12)
    np.testing.assert_array_equal(u[k_sat:], 1.0)
    # clamped: the integrator stopped at the first value past the limit
    assert law.state[0] == pytest.approx(k_sat * DT * v, rel=1e-12)


def test_anti_windup_stops_integration_while_saturated():
    ki, v = 20000.0, 0.01
    law = PidLaw(gains(ki=ki), KA)
    for _ in range(10000):                                # 10 s saturated at +1
        law.command(state(-v))
    held = law.state[0]
    step = ki * DT * v / KA                               # one step of integration in u
    assert 1.0 <= held * ki / KA < 1.0 + step
    # the error reverses: the command leaves saturation after one step, there is no
    # wound-up integral to undo
    assert law.command(state(+v)) == 1.0
    u = law.command(state(+v))
    assert u == pytest.approx(ki * (held - DT * v) / KA, rel=1e-12) and u < 1.0
    # without anti-windup the integral would have been 10 s * v, i.e. 2.65 x the limit
    assert ki * 10.0 * v / KA > 2.5
    # pushing into the stroke guard counts as saturation too: at the end stop the guard
    # cuts an extending command to 0 and the integrator stops after its first step
    law.reset()
    at_stop = state(-v, stroke=0.05)
    assert all(law.command(at_stop) == 0.0 for _ in range(100))
    assert law.state[0] == pytest.approx(DT * v, rel=1e-12)


def test_leaky_integrator_closed_form():
    ki, v, leak = 1000.0, 0.02, 0.25                      # N/m, m/s, s
    law = PidLaw(gains(ki=ki, leak_s=leak), KA)
    u = np.array([law.command(state(-v)) for _ in range(3000)])
    lam = math.exp(-DT / leak)
    k = np.arange(3000)
    ref = ki * DT * v * (1.0 - lam ** k) / (1.0 - lam) / KA
    np.testing.assert_allclose(u, ref, rtol=1e-10)
    # it settles at the finite gain Ki * leak * e (a high-pass, not a pure integrator)
    assert u[-1] == pytest.approx(ki * v * leak / KA, rel=2e-3)


def test_derivative_filter_is_the_first_order_exponential():
    kd, tf, s = 50.0, 0.005, 2.0                          # kg, s, m/s^2
    law = PidLaw(gains(kd=kd, deriv_filter_s=tf), KA)
    # the seat accelerates downward at s from rest: z1dot[k] = -s k dt, error slope +s. The
    # difference steps from 0 (first sample: none) to s, so D is the filter's step response
    u = np.array([law.command(state(-s * k * DT)) for k in range(60)])
    t = DT * np.arange(60)
    np.testing.assert_allclose(u, kd * s * (1.0 - np.exp(-t / tf)) / KA, rtol=1e-9, atol=1e-15)
    # a step of the error by de (after a first sample) is an impulse of de/dt into the
    # filter: the decaying exponential (1 - alpha) alpha^(k-1) de/dt, alpha = exp(-dt/Tf)
    law.reset()
    de = 0.001
    law.command(state(0.0))
    u = np.array([law.command(state(-de)) for _ in range(40)])
    a = math.exp(-DT / tf)
    np.testing.assert_allclose(u, kd * (1 - a) * a ** np.arange(40) * de / DT / KA,
                               rtol=1e-9, atol=1e-15)
    # Tf = 0: the raw backward difference
    raw = PidLaw(gains(kd=kd), KA)
    raw.command(state(0.0))
    assert raw.command(state(-de)) == pytest.approx(kd * de / DT / KA, rel=1e-12)


def test_first_sample_of_a_drive_does_not_kick():
    law = PidLaw(gains(kd=80.0, deriv_filter_s=0.005), KA)
    assert law.command(state(-0.3)) == 0.0                # no previous error: no derivative
    law.reset()
    assert law.command(state(-0.3)) == 0.0


def test_nan_and_inf_give_zero_and_leave_the_states():
    law = PidLaw(gains(kp=1000.0, ki=5000.0, kd=20.0, leak_s=1.0, deriv_filter_s=0.005),
                 KA)
    for _ in range(20):
        law.command(state(-0.05))
    before = law.state.copy()
    for bad in (np.nan, np.inf, -np.inf):
        x = state(-0.05)
        x[3] = bad
        assert law.command(x) == 0.0
        np.testing.assert_array_equal(law.state, before)
    assert law.command(np.full(7, np.nan)) == 0.0
    with pytest.raises(ValueError, match=r"shape \(7,\), got \(6,\)"):
        law.command(np.zeros(6))


def test_stroke_guard_is_applied_after_the_pid():
    law = PidLaw(gains(kp=3000.0), KA)
    x = state(-0.2, stroke=0.045)                         # extending, 90 % of the end stop
    raw = min(1.0, 3000.0 * 0.2 / KA)
    assert law.command(x) == pytest.approx(min(raw, (0.05 - 0.045) / 0.01), rel=1e-12)
    law.stroke_limit_m = 0.0                              # guard off
    assert law.command(x) == pytest.approx(raw, rel=1e-12)


def test_reset_makes_two_drives_identical(model):
    law = make_pid()
    z = road_samples(Scenario(road_class="C", speed_kmh=60, distance_m=30.0, seed=2,
                              controller="passive"))
    x0 = equilibrium_state(z[0])
    first = simulate_pid(model, law, z, x0)
    assert np.any(law.state != 0.0)
    second = simulate_pid(model, law, z, x0)
    np.testing.assert_array_equal(first.u, second.u)
    # the same by hand with command(), after reset()
    law.reset()
    assert np.all(law.state[:2] == 0.0) and np.isnan(law.state[2])   # no previous error
    u1 = [law.command(x) for x in first.x]
    law.reset()
    u2 = [law.command(x) for x in first.x]
    assert u1 == u2


def test_compiled_loop_is_command_stepwise(model):
    """simulate_pid equals u[k] = law.command(x[k]) with the plant's own step, to the bit."""
    law = make_pid()
    z = road_samples(Scenario(road_class="D", speed_kmh=60, distance_m=40.0, seed=1,
                              controller="passive"))
    x0 = equilibrium_state(z[0])
    fast = simulate_pid(model, law, z, x0)
    state_after = law.state.copy()
    law.reset()
    x, nxt = x0.copy(), np.empty(7)
    U = np.empty(len(z))
    for k in range(len(z)):
        U[k] = law.command(x)
        plant_step(model.Ad, model.Bd, model.Hd, x, U[k], z[k], nxt)
        x, nxt = nxt, x
    np.testing.assert_array_equal(fast.u, U)
    np.testing.assert_array_equal(law.state, state_after)


def test_stepwise_loop_of_the_engine_equals_the_compiled_one(model):
    """The engine's simulate() runs a PID in its compiled loop; it equals the Python
    stepwise loop (law.command per step) to the bit, states and commands."""
    from seat_control import closed_loop
    law = make_pid()
    z = road_samples(Scenario(road_class="B", speed_kmh=100, distance_m=30.0, seed=0,
                              controller="passive"))
    a = closed_loop.simulate_stepwise(model, law, z, equilibrium_state(z[0]))
    b = closed_loop.simulate(model, law, z, equilibrium_state(z[0]))
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.accel, b.accel)


def test_tuned_pid_lowers_aw_against_passive_on_b80(model):
    sc = Scenario(road_class="B", speed_kmh=80, distance_m=100.0, seed=0, controller="passive")
    z = road_samples(sc)
    x0 = equilibrium_state(z[0])
    passive = evaluate(simulate(model, make_controller("passive"), z, x0).accel, 1000.0).aw_rms
    tr = simulate_pid(model, make_pid(), z, x0)
    active = evaluate(tr.accel, 1000.0).aw_rms
    assert active < 0.9 * passive
    assert np.max(np.abs(tr.x[:, 0] - tr.x[:, 2])) <= 0.05


@pytest.mark.parametrize("kw,match", [
    (dict(gains=PidGains(-1.0, 0.0, 0.0, 1.0, 0.0)), "kp_n_s_per_m must be >= 0"),
    (dict(gains=PidGains(0.0, math.nan, 0.0, 1.0, 0.0)), "ki_n_per_m must be finite"),
    (dict(gains=PidGains(0.0, 0.0, math.inf, 1.0, 0.0)), "kd_kg must be finite"),
    (dict(gains=PidGains(0.0, 0.0, 0.0, 0.0, 0.0)), "leak_s must be > 0"),
    (dict(gains=PidGains(0.0, 0.0, 0.0, 1.0, -0.001)), "deriv_filter_s must be >= 0"),
    (dict(gains=PidGains("a", 0.0, 0.0, 1.0, 0.0)), "kp_n_s_per_m must be a number"),
    (dict(dt_s=0.0), "dt_s must be > 0"),
])
def test_invalid_inputs_are_refused(kw, match):
    with pytest.raises(DesignError, match=match):
        make_pid(**kw)


def test_loop_refuses_a_step_mismatch(model):
    with pytest.raises(DesignError, match="differs from the model's step"):
        simulate_pid(model, make_pid(dt_s=2e-3), np.zeros(10))


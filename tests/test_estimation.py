"""Kalman filter from the seat kit: accuracy on a simulated drive, Riccati check, observability,
closed-loop stability, reduction to full-state feedback, the study API and every error path."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are, solve_discrete_are
from scipy.signal import welch

from road_profile import RoadSpec, SyntheticRoad, n_samples_for, road_class, road_time_series
from road_profile.errors import RoadError
from seat_control.closed_loop import simulate
from seat_control.closed_loop_est import closed_loop_matrix, measurement_noise, simulate_estimated
from seat_control.controllers import make_controller, saturate
from seat_control.errors import DesignError, EstimatorError
from seat_control.estimation import (
    FD, N_EST, SENSORS, ZETA, SensorSpec, covariance_history, design_kalman,
    design_lqg, estimator_model, filter_record, gain_on_estimate, kf_step, measurement_matrix,
    observability, relative_coordinates, relative_model, road_velocity_intensity,
)
from seat_sim import TABLE1, discretize, equilibrium_state

LQR = make_controller("lqr")
MODEL = discretize(TABLE1, 1e-3)


def _drive(road="B", speed_kmh=100.0, distance_m=250.0, seed=0):
    n = n_samples_for(distance_m=distance_m, speed_kmh=speed_kmh, dt_s=1e-3)
    return road_time_series(SyntheticRoad(RoadSpec(road, seed=seed)), speed_kmh, 1e-3, n)


@pytest.fixture(scope="module")
def kf_b100():
    """The textbook filter of the accuracy test: matched to the drive (class B, 100 km/h) and
    with the shaping-filter corner at the synthetic road's own lower band edge, 0.011 cycles/m
    (the default corner, 0.1, is tuned for comfort and is deliberately over-confident about
    the absolute level, so its Riccati covariance is not a prediction of the error)."""
    return design_kalman(TABLE1, SensorSpec(), "B", 100.0, road_corner_cycles_m=0.011)


# ----------------------------------------------------------------------------- accuracy

def test_estimates_of_each_state_on_a_simulated_b_road_drive(kf_b100):
    """Feed the filter the noisy seat-kit measurements of a 250 m drive at 100 km/h on class B
    (plant under the paper's full-state LQR) and compare every estimate with the true state.

    Measured RMS error / RMS of the state itself (seeds 0-5, first 1 s skipped), and why:

    ======= =========== ================================================================
    state   measured    reason
    ======= =========== ================================================================
    z1dot   0.027-0.045 integrated seat accelerometer, anchored by the suspension model
    z2dot   0.026-0.039 same, floor accelerometer
    Fa      0.013-0.018 seat accelerometer x m1 minus the spring/damper forces (stroke)
    z3dot   0.062-0.066 wheel seen only through the bus suspension force on the 4 t body
    z1      0.31-0.44   absolute: the common level of masses and road is only weakly
    z2      0.28-0.36   observable (double-integrated accelerations whose bias is being
    z3      0.46-0.49   learnt, high-passed at ~0.02 Hz) -- 22-35 % even above 0.5 Hz
    zeta    0.50-0.52   same; the road is never measured
    stroke  0.014-0.019 measured directly (0.2 mm noise)
    z2-z3   0.006-0.009 bus suspension deflection, from the floor accelerometer and model
    z3-zeta 0.34-0.38   tyre deflection: wheel hop barely reaches the floor accelerometer
    ======= =========== ================================================================

    Bounds are ~1.5x the worst measured value. Independently of those, every empirical RMS
    error must not exceed the steady-state standard deviation the Riccati solution predicts
    (measured 0.87-0.91 of it: the design is conservative, its road prior is flat below n_c v
    and it allows for an actuator deviation, a force drift and biases the plant does not have).
    Large absolute-position errors do not mean poor comfort: they sit where Wk weighs little
    (test_noisy_closed_loop_stays_close_to_full_state_lqr).
    """
    kd = kf_b100
    z = _drive("B", 100.0, 250.0, seed=0)
    tr = simulate(MODEL, LQR, z, equilibrium_state(z[0]))
    n = z.shape[0]
    xa = np.c_[tr.x, z, np.zeros((n, kd.n_states - 8))]      # true [x; zeta; Fd = 0; bias = 0]
    y = (xa[:, :9] @ measurement_matrix(TABLE1, kd.sensors).T
         + measurement_noise(kd, n, seed=[0, 7]))
    xh = filter_record(kd, y, tr.u, kd.initial_estimate(z[0]))
    s = slice(1000, None)
    err_rms = np.sqrt(np.mean((xh - xa)[s] ** 2, axis=0))
    state_rms = np.sqrt(np.mean(xa[s] ** 2, axis=0))
    ratio = dict(zip(kd.state_names, err_rms / np.where(state_rms > 0, state_rms, np.inf)))
    bounds = {"z1": 0.65, "z1dot": 0.07, "z2": 0.55, "z2dot": 0.06, "z3": 0.70,
              "z3dot": 0.10, "Fa": 0.03, "zeta": 0.75}
    for name, bound in bounds.items():
        assert ratio[name] < bound, f"{name}: RMS error / RMS = {ratio[name]:.3f} >= {bound}"
    # the force drift and the biases are zero in this plant; their estimates stay small
    assert kd.state_names[FD] == "Fd" and err_rms[FD] < 5.0
    assert kd.state_names[9:] == ("bias_seat_accel", "bias_floor_accel")
    assert np.all(err_rms[9:] < 0.002)                     # m/s^2
    # relative coordinates: stroke (measured) and bus suspension deflection are accurate
    T = relative_coordinates()
    er = np.sqrt(np.mean(((xh - xa)[:, :9] @ T.T)[s] ** 2, axis=0))
    rr = er / np.sqrt(np.mean((xa[:, :9] @ T.T)[s] ** 2, axis=0))
    assert rr[0] < 0.03 and rr[2] < 0.015 and rr[4] < 0.55  # z1-z2, z2-z3, z3-zeta
    # consistent with the design's predicted error (never worse than the Riccati std)
    assert np.all(err_rms <= kd.steady_state_std())


def test_filter_converges_from_an_unknown_start(kf_b100):
    """Started at zero while the seat sits 3 cm up on its stroke: the estimate locks on."""
    z = np.zeros(4000)
    x0 = np.zeros(7)
    x0[0] = 0.03                                             # seat 3 cm above the floor
    tr = simulate_estimated(MODEL, kf_b100, LQR, z, x0, noise=False)
    stroke_err = (tr.x_hat[:, 0] - tr.x_hat[:, 2]) - (tr.x[:, 0] - tr.x[:, 2])
    assert abs(stroke_err[0]) > 0.01 and np.max(np.abs(stroke_err[-1000:])) < 1e-4
    assert np.max(np.abs(tr.x[-1000:, :6])) < 2e-3          # and the loop settles


def test_accelerometer_offsets_are_absorbed_by_the_bias_states():
    """A 0.1 m/s^2 offset on both accelerometers (about 10 mg, an uncalibrated MEMS offset) on
    a flat road. With the bias states the filter learns it (slowest estimator mode ~3 s) and
    the seat ends up centred; without them the double-integrated offset is read as an
    absolute level and the paper's gain pushes the seat tens of mm down its stroke."""
    z = np.zeros(40000)
    kd = design_kalman()
    tr = simulate_estimated(MODEL, kd, LQR, z, noise=False, bias=[0.1, 0.0, 0.1])
    stroke = tr.x[:, 0] - tr.x[:, 2]
    assert np.max(np.abs(stroke[-5000:])) < 2e-3
    np.testing.assert_allclose(tr.x_hat[-1, 9:], [0.1, 0.1], rtol=0.1)
    nob = design_kalman(accel_bias_drift_m_s2_sqrt_s=0.0)
    assert nob.n_states == 9
    tr0 = simulate_estimated(MODEL, nob, LQR, z, noise=False, bias=[0.1, 0.0, 0.1])
    assert np.max(np.abs(tr0.x[-5000:, 0] - tr0.x[-5000:, 2])) > 0.02


# ----------------------------------------------------------------------------- Riccati

def test_gain_agrees_with_an_independent_discrete_riccati_solution(kf_b100):
    kd = kf_b100
    GQG = kd.G @ kd.Qw @ kd.G.T
    P = solve_discrete_are(kd.A.T, kd.C.T, GQG, kd.R)
    S = kd.C @ P @ kd.C.T + kd.R
    M_ref = np.linalg.solve(S, kd.C @ P).T
    L_ref = kd.A @ M_ref
    d = np.sqrt(np.diag(P))                                  # compare in each state's scale
    np.testing.assert_allclose(kd.P / np.outer(d, d), P / np.outer(d, d), atol=1e-6)
    sy = np.sqrt(np.diag(S))
    np.testing.assert_allclose(kd.M * sy[None, :] / d[:, None],
                               M_ref * sy[None, :] / d[:, None], atol=1e-6)
    np.testing.assert_allclose(kd.L * sy[None, :] / d[:, None],
                               L_ref * sy[None, :] / d[:, None], atol=1e-6)
    # the a-priori Riccati equation holds for the design's P
    res = kd.A @ kd.P @ kd.A.T - kd.L @ S @ kd.L.T + GQG - kd.P
    assert np.max(np.abs(res / np.outer(d, d))) < 1e-6
    assert np.max(np.abs(kd.poles)) < 1.0


def test_kf_step_is_the_textbook_update(kf_b100):
    kd = kf_b100
    rng = np.random.default_rng(3)
    x_pred = rng.normal(size=kd.n_states) * 1e-3
    y = rng.normal(size=kd.n_outputs)
    K = gain_on_estimate(LQR, kd.n_states)
    xf_ref = x_pred + kd.M @ (y - kd.C @ x_pred)
    u_ref = saturate(-float(K @ xf_ref))
    xp_ref = kd.A @ xf_ref + kd.B * u_ref
    xp = x_pred.copy()
    xf = np.empty(kd.n_states)
    u = kf_step(kd.A, kd.B, kd.C, kd.M, K, xp, y, xf)
    assert u == pytest.approx(u_ref, abs=1e-12)
    np.testing.assert_allclose(xf, xf_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(xp, xp_ref, rtol=1e-12, atol=1e-15)


def test_kf_step_applies_the_stroke_guard_it_is_given(kf_b100):
    """The estimator path takes the node's stroke_limit_m and stroke_taper: before, kf_step
    used the defaults whatever the node was set to, so a real seat (which must run on the
    estimate) had no end-stop protection at the limit its operator set."""
    from seat_control.controllers import stroke_guard
    kd = kf_b100
    K = gain_on_estimate(LQR, kd.n_states)
    x_pred = np.zeros(kd.n_states)
    x_pred[0], x_pred[2] = 0.0055, 0.0       # estimated stroke 5.5 mm, extending
    K = K.copy()
    K[:] = 0.0
    K[1] = -10.0                            # u = +10 * z1dot: push further out
    x_pred[1] = 0.05                        # -> u = 0.5 before the guard
    y = kd.C @ x_pred                       # a measurement that confirms the prediction
    xf_ref = x_pred + kd.M @ (y - kd.C @ x_pred)
    u_free = saturate(-float(K @ xf_ref))
    assert u_free > 0.3
    for limit, taper in ((0.0, 0.8), (0.006, 0.8), (0.05, 0.8), (0.006, 0.5)):
        xp, xf = x_pred.copy(), np.empty(kd.n_states)
        u = kf_step(kd.A, kd.B, kd.C, kd.M, K, xp, y, xf, limit, taper)
        want = stroke_guard(u_free, xf_ref[0] - xf_ref[2], limit, taper)
        assert u == pytest.approx(want, abs=1e-12), (limit, taper)
    # and the 6 mm limit really acts here: the command pushing on toward the end stop is
    # cut (5.5 mm of 6: to (6 - 5.5) / (6 - 4.8) = 0.417), while the guard off passes it
    cut = kf_step(kd.A, kd.B, kd.C, kd.M, K, x_pred.copy(), y, np.empty(kd.n_states), 0.006,
                  0.8)
    free = kf_step(kd.A, kd.B, kd.C, kd.M, K, x_pred.copy(), y, np.empty(kd.n_states), 0.0,
                   0.8)
    assert free == pytest.approx(u_free, abs=1e-12)
    assert cut == pytest.approx((0.006 - 0.0055) / (0.006 * 0.2), abs=1e-3) and cut < free


# ----------------------------------------------------------------------------- road model

def test_road_shaping_filter_matches_iso8608():
    rc = road_class("B")
    v = 100 / 3.6
    q = road_velocity_intensity("B", 100.0)
    assert q == pytest.approx(2 * math.pi**2 * rc.phi_n0_m3 * rc.n0_cycles_m**2 * v)
    # one-sided PSD of the shaped road 2q/(a^2 + w^2) -> ISO Phi(f/v)/v above the corner
    a = 2 * math.pi * 0.011 * v
    f = np.array([5.0, 10.0, 20.0])                         # >= 15x the 0.31 Hz corner
    psd_model = 2 * q / (a**2 + (2 * math.pi * f) ** 2)
    psd_iso = rc.psd_m3(f / v) / v
    np.testing.assert_allclose(psd_model, psd_iso, rtol=0.01)
    # the sampled shaping filter of the design has the exact stationary variance q / (2a)
    for corner in (0.011, 0.1):
        mdl = estimator_model(road_class="B", speed_kmh=100.0, road_corner_cycles_m=corner)
        a_c = 2 * math.pi * corner * v
        assert mdl.road_pole == pytest.approx(math.exp(-a_c * 1e-3), rel=1e-12)
        assert mdl.Qw[0, 0] / (1 - mdl.road_pole**2) == pytest.approx(q / (2 * a_c), rel=1e-9)
    # independently: Welch PSD of the synthetic road the simulator is driven with
    z = _drive("B", 100.0, 1000.0, seed=1)
    fw, pw = welch(z, fs=1000.0, nperseg=4096)
    band = (fw > 1.0) & (fw < 30.0)
    ratio = np.mean(pw[band] / (rc.psd_m3(fw[band] / v) / v))
    assert 0.8 < ratio < 1.2


# ----------------------------------------------------------------------------- observability

def test_absolute_level_is_unobservable_with_a_random_walk_road():
    rw = estimator_model(road_corner_cycles_m=0.0)
    n = rw.A.shape[0]
    ob = observability(rw.A, rw.C, rw.dt_s, units=rw.state_units)
    assert ob.rank == n - 1
    common = np.zeros(n)
    common[[0, 2, 4, ZETA]] = 0.5                           # z1 = z2 = z3 = zeta
    assert abs(abs(float(ob.unobservable[:, 0] @ common)) - 1.0) < 1e-9
    assert np.min(ob.pbh_margin) < 1e-12                    # the mode at z = 1
    with pytest.raises(EstimatorError, match="random walk.*unobservable"):
        design_kalman(road_corner_cycles_m=0.0)
    # with the shaping filter's corner the level is observable, but only weakly
    leaky = estimator_model()
    ob2 = observability(leaky.A, leaky.C, leaky.dt_s, units=leaky.state_units)
    assert ob2.rank == n and 1e-12 < np.min(ob2.pbh_margin) < 1e-2
    # without the stroke sensor a static stroke offset balanced by Fd is unobservable too
    acc_only = estimator_model(sensors=SensorSpec(("seat_accel", "floor_accel")))
    ob3 = observability(acc_only.A, acc_only.C, acc_only.dt_s, units=acc_only.state_units)
    assert ob3.rank == acc_only.A.shape[0] - 1


@pytest.mark.slow          # ~2 s of CPU (make check stays under a minute)
def test_covariance_of_the_absolute_level_grows_without_a_corner():
    """Time-varying Kalman recursion over 20 s from a known start (class B, 100 km/h): with the
    random walk the std of z1 keeps growing (8.3, 21.8, 29.8, 33.2 mm at 5, 10, 15, 20 s:
    drift); with the corner it settles at the design's 3.9 mm within 10 s. The velocity
    uncertainty settles either way (5.9 and 2.8 mm/s): only the absolute level drifts."""
    rw = estimator_model(road_class="B", road_corner_cycles_m=0.0)
    h_rw = covariance_history(rw, 20000, every=2500)
    kd = design_kalman(road_class="B", road_corner_cycles_m=0.011)
    h_lk = covariance_history(kd, 20000, every=2500)
    std_rw, std_lk = np.sqrt(h_rw[:, 0]), np.sqrt(h_lk[:, 0])
    assert np.all(np.diff(std_rw[1:]) > 0)                  # still growing at 20 s
    assert std_rw[-1] > 5 * std_lk[-1]
    assert std_lk[-1] == pytest.approx(kd.steady_state_std()[0], rel=0.02)
    v_rw = np.sqrt(h_rw[:, 1])
    assert v_rw[-1] < 0.01 and v_rw[-1] - v_rw[-2] < 0.01 * v_rw[-1]


# ----------------------------------------------------------------------------- closed loop

@pytest.mark.parametrize("gain", ["lqr", "lqg"])
def test_closed_loop_with_the_estimator_is_stable(gain):
    K = LQR if gain == "lqr" else design_lqg()
    kd = design_kalman()
    Acl = closed_loop_matrix(MODEL, kd, K)
    eig = np.linalg.eigvals(Acl)
    assert np.max(np.abs(eig)) < 1.0
    # separation principle: plant under -K, and the filter's own poles
    Kx = gain_on_estimate(K, kd.n_states)
    Ae = MODEL.Ad - np.outer(MODEL.Bd, Kx[:7])
    ref = np.r_[np.linalg.eigvals(Ae) if gain == "lqr" else [], np.linalg.eigvals(
        kd.A - kd.L @ kd.C)]
    for lam in ref:
        assert np.min(np.abs(eig - lam)) < 1e-8
    # robust to the paper's seat wear (k1, c1 at 50 %) and driver mass (50-120 kg)
    for plant in (TABLE1.with_(k1=0.5 * TABLE1.k1, c1=0.5 * TABLE1.c1),
                  TABLE1.with_(m1=70.0), TABLE1.with_(m1=140.0)):
        assert np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(
            discretize(plant, 1e-3), kd, K)))) < 1.0


def test_noisy_closed_loop_stays_close_to_full_state_lqr():
    from seat_control.comfort import evaluate

    z = _drive("B", 100.0, 250.0, seed=2)
    x0 = equilibrium_state(z[0])
    aw_full = evaluate(simulate(MODEL, LQR, z, x0).accel, 1000.0).aw_rms
    tr = simulate_estimated(MODEL, design_kalman(speed_kmh=100.0), LQR, z, x0, seed=2)
    assert np.all(np.isfinite(tr.x)) and tr.x_hat.shape == (z.size, 11)
    assert tr.y.shape == (z.size, 3)
    aw = evaluate(tr.accel, 1000.0).aw_rms
    assert aw_full < aw < 1.10 * aw_full                    # the 10 % goal


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
def test_zero_noise_and_all_states_measured_reduces_to_full_state_feedback():
    kd = design_kalman(TABLE1, SensorSpec.all_states(0.0), "B", 100.0)
    z = _drive("B", 100.0, 100.0, seed=0)
    x0 = equilibrium_state(z[0])
    full = simulate(MODEL, LQR, z, x0)
    est = simulate_estimated(MODEL, kd, LQR, z, x0, noise=False,
                             x_hat0=kd.initial_estimate(z[0]))
    np.testing.assert_allclose(est.u, full.u, atol=1e-9)
    np.testing.assert_allclose(est.x_hat[:, :7], full.x, atol=1e-9)


def test_lqg_gain_needs_no_absolute_position():
    lq = design_lqg()
    common = np.zeros(N_EST)
    common[[0, 2, 4, ZETA]] = 1.0
    assert abs(lq.K_est @ common) < 1e-9 and lq.K_est[FD] == 0.0
    # independent continuous Riccati solution on the relative model
    Ar, Br, _ = relative_model()
    S = solve_continuous_are(Ar, Br, lq.Q, lq.R)
    np.testing.assert_allclose(lq.K_rel, (np.linalg.solve(lq.R, Br.T @ S)).ravel(), rtol=1e-6)
    assert np.all(np.linalg.eigvals(Ar - Br @ lq.K_rel[None, :]).real < 0)
    # whereas the paper's gain does: K_z1 + K_z2 + K_z3 = 10.5 per metre of common level
    assert gain_on_estimate(LQR) @ common == pytest.approx(10.52, abs=0.01)


# ----------------------------------------------------------------------------- study API

def test_estimation_comparison_rows_and_outputs(tmp_path):
    from seatstack.study.estimation import (ESTIMATION_KEYS, VARIANTS, aggregate_estimation,
                                            run_estimation_comparison,
                                            write_estimation_outputs)

    rows = run_estimation_comparison(seeds=[0], distance_m=60.0, scenarios=[("C", 60.0)])
    assert [r["variant"] for r in rows] == list(VARIANTS)
    assert all(set(ESTIMATION_KEYS) <= set(r) for r in rows)
    aw = {r["variant"]: r["aw_rms"] for r in rows}
    assert aw["lqr-full"] < aw["lqr-kf"] < 1.1 * aw["lqr-full"] < aw["passive"]
    agg = aggregate_estimation(rows)
    assert {a["variant"]: a["ratio_to_full"] for a in agg}["lqr-full"] == pytest.approx(1.0)
    paths = write_estimation_outputs(rows, tmp_path / "est")
    assert [p.name for p in paths] == ["estimation.json", "estimation.md", "estimation.png"]
    doc = json.loads(paths[0].read_text())
    assert len(doc["runs"]) == 4 and len(doc["aggregate"]) == 4
    assert "| C | 60 |" in paths[1].read_text()
    assert paths[2].stat().st_size > 1000


@pytest.mark.parametrize("kwargs,match", [
    (dict(seeds=[-1]), "seeds must be integers >= 0"),
    (dict(seeds=[]), "at least one seed"),
    (dict(distance_m=0.0), "distance_m must be"),
    (dict(variants=("lqr-full", "mpc")), "unknown variant 'mpc'"),
    (dict(scenarios=[("B", -40.0)]), "speed must be > 0"),
])
def test_estimation_comparison_bad_inputs(kwargs, match):
    from seatstack.errors import SeatstackError
    from seatstack.study.estimation import run_estimation_comparison

    with pytest.raises(SeatstackError, match=match):
        run_estimation_comparison(**kwargs)


# ----------------------------------------------------------------------------- errors

@pytest.mark.parametrize("kwargs,match", [
    (dict(sensors=("seat_accel", "gyro")), r"unknown sensor 'gyro'; known: seat_accel"),
    (dict(sensors=()), "at least one sensor"),
    (dict(sensors="stroke"), "sequence of sensor names"),
    (dict(sensors=("stroke", "stroke")), "'stroke' is listed more than once"),
    (dict(noise_rms=(0.02, -1e-4, 0.02)), r"noise_rms of sensor 'stroke' must be a finite "
                                          r"number >= 0 m, got -0.0001"),
    (dict(noise_rms=(0.02, float("nan"), 0.02)), "noise_rms of sensor 'stroke'"),
    (dict(noise_rms=(0.02,)), "noise_rms must have 3 values"),
    (dict(noise_rms={"force": 1.0}), "noise_rms names sensor 'force'"),
])
def test_sensor_spec_rejects_bad_inputs(kwargs, match):
    with pytest.raises(EstimatorError, match=match) as info:
        SensorSpec(**kwargs)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("kwargs,match", [
    (dict(speed_kmh=0.0), "speed_kmh must be a finite number > 0 km/h, got 0.0"),
    (dict(dt_s=-1e-3), "dt_s must be a finite number > 0 s"),
    (dict(road_corner_cycles_m=-0.01), "road_corner_cycles_m must be"),
    (dict(actuator_noise_n=-2.0), "actuator_noise_n must be a finite number >= 0 N"),
    (dict(force_drift_n_sqrt_s=0.0), "force_drift_n_sqrt_s must be"),
    (dict(sensors=("seat_accel",)), "must be a SensorSpec"),
])
def test_design_rejects_bad_inputs(kwargs, match):
    with pytest.raises(EstimatorError, match=match) as info:
        design_kalman(**kwargs)
    assert "\n" not in str(info.value)


def test_error_types_and_other_bad_inputs(kf_b100):
    assert issubclass(EstimatorError, DesignError) and issubclass(EstimatorError, ValueError)
    with pytest.raises(RoadError, match="unknown road class 'Z'"):
        design_kalman(road_class="Z")
    with pytest.raises(EstimatorError, match="gain K must have 7 or 9 values, got 3"):
        gain_on_estimate([1.0, 2.0, 3.0])
    with pytest.raises(EstimatorError, match=r"y must have shape \(N, 3\)"):
        filter_record(kf_b100, np.zeros((10, 2)), np.zeros(10))
    with pytest.raises(EstimatorError, match="u must have 10 samples"):
        filter_record(kf_b100, np.zeros((10, 3)), np.zeros(9))
    with pytest.raises(EstimatorError, match="model.dt_s"):
        simulate_estimated(discretize(TABLE1, 2e-3), kf_b100, LQR, np.zeros(10))
    with pytest.raises(EstimatorError, match="noise scale factor"):
        SensorSpec().scaled(-1.0)
    kd = kf_b100
    n = kd.n_states
    with pytest.raises(EstimatorError, match="kf_update: shapes"):
        kf_step(kd.A, kd.B, kd.C, kd.M, np.zeros(n), np.zeros(n), np.zeros(3), np.zeros(n - 2))
    with pytest.raises(EstimatorError, match="K must have one gain per estimator state"):
        kf_step(kd.A, kd.B, kd.C, kd.M, np.zeros(9), np.zeros(n), np.zeros(3), np.zeros(n))


def test_sensor_spec_defaults_and_helpers():
    s = SensorSpec()
    assert s.sensors == ("seat_accel", "stroke", "floor_accel")
    assert s.noise_rms == (0.02, 2e-4, 0.02) and s.units == ("m/s^2", "m", "m/s^2")
    f = SensorSpec(("seat_accel", "stroke", "floor_accel", "force"), {"stroke": 5e-4})
    assert f.noise_rms == (0.02, 5e-4, 0.02, 2.0) and f.is_real
    assert not SensorSpec.all_states().is_real
    assert SensorSpec().scaled(10).noise_rms == pytest.approx((0.2, 2e-3, 0.2))
    assert hash(f) == hash(SensorSpec(f.sensors, f.noise_rms))   # usable as a cache key
    assert set(SENSORS) >= {"seat_accel", "stroke", "floor_accel", "force"}
    # measurement rows: stroke = z1 - z2, force reads Fa, seat accel feels Fd like Fa
    C = measurement_matrix(TABLE1, f)
    assert C[1, 0] == 1.0 and C[1, 2] == -1.0 and C[3, 6] == 1.0
    assert C[0, FD] == C[0, 6] == pytest.approx(1.0 / TABLE1.m1)


def test_seat_kit_is_the_default_set_plus_an_optional_force_sensor():
    from seat_control.estimation import DEFAULT_SENSORS, seat_kit
    assert seat_kit().sensors == DEFAULT_SENSORS == ("seat_accel", "stroke", "floor_accel")
    kd = design_kalman(TABLE1, seat_kit(True), speed_kmh=80.0)
    assert kd.sensors.sensors[-1] == "force" and kd.C.shape[0] == 4 and kd.C[3, 6] == 1.0

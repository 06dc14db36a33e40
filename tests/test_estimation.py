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
    absolute = make_controller("lqr", level_corner_hz=0.0)    # the gain on absolute heights
    tr0 = simulate_estimated(MODEL, nob, absolute, z, noise=False, bias=[0.1, 0.0, 0.1])
    pushed = np.max(np.abs(tr0.x[-5000:, 0] - tr0.x[-5000:, 2]))
    assert pushed > 0.02
    # the road-level reference takes the drifting level out, but not the velocity bias
    tr1 = simulate_estimated(MODEL, nob, LQR, z, noise=False, bias=[0.1, 0.0, 0.1])
    assert 2e-3 < np.max(np.abs(tr1.x[-5000:, 0] - tr1.x[-5000:, 2])) < pushed / 2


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


# ----------------------------------------------------------------------------- the estimator object

def _ref_guard(u, stroke, limit, taper):
    """The stroke guard written out again (the reference of the tests below)."""
    if limit <= 0.0:
        return u
    on, span = taper * limit, limit - taper * limit
    if stroke > on and u > 0.0:
        return min(u, max(0.0, (limit - stroke) / span) if span > 0 else 0.0)
    if stroke < -on and u < 0.0:
        return max(u, -max(0.0, (limit + stroke) / span) if span > 0 else 0.0)
    return u


def _numpy_kalman(kd, K, Y, x_pred0, limit, taper):
    """Plain numpy steady-state Kalman recursion with the guarded law, in python-control's
    predictor form x[k+1|k] = A x[k|k-1] + B u + L (y - C x[k|k-1]) (L = A M); the filtered
    x[k|k] = x[k|k-1] + M (y - C x[k|k-1]) is what u is computed from."""
    xp = np.array(x_pred0, dtype=float)
    U, XF, XP = [], [], []
    for y in Y:
        e = y - kd.C @ xp
        xf = xp + kd.M @ e
        u = _ref_guard(float(np.clip(-K @ xf, -1.0, 1.0)), xf[0] - xf[2], limit, taper)
        xp = kd.A @ xp + kd.B * u + kd.L @ e
        U.append(u), XF.append(xf), XP.append(xp)
    return np.array(U), np.array(XF), np.array(XP)


@pytest.mark.parametrize("limit, taper", [(0.05, 0.8), (0.004, 0.5), (0.0, 0.8)])
def test_steady_state_kalman_is_the_numpy_recursion(kf_b100, limit, taper):
    """SteadyStateKalman.step over a random measurement sequence against the recursion
    written in numpy: the same commands and estimates to round-off, stroke guard included
    (the 4 mm limit makes the guard act on ~300 of the 2000 steps; saturation on ~400)."""
    from seat_control.kalman import SteadyStateKalman
    kd = kf_b100
    rng = np.random.default_rng(11)
    n = 2000
    # a moving seat: slow random walk of the readings plus white noise of a few sensor RMS
    Y = (np.cumsum(rng.normal(size=(n, kd.n_outputs)), axis=0) * kd.noise_rms
         + rng.normal(size=(n, kd.n_outputs)) * kd.noise_rms * 10.0)
    x0 = rng.normal(size=kd.n_states) * 1e-3
    K = gain_on_estimate(LQR, kd.n_states) * 2.0        # a strong gain: saturates at times
    kf = SteadyStateKalman(kd, K, stroke_limit_m=limit, stroke_taper=taper, x_hat0=x0)
    xp_ref, xf_ref = kf.x_pred, kf.x_filt
    U = np.empty(n)
    XF = np.empty((n, kd.n_states))
    XP = np.empty((n, kd.n_states))
    for k in range(n):
        U[k] = kf.step(np.ascontiguousarray(Y[k]))
        XF[k], XP[k] = kf.x_filt, kf.x_pred
    assert kf.x_pred is xp_ref and kf.x_filt is xf_ref     # stepped in place
    U0, XF0, XP0 = _numpy_kalman(kd, K, Y, x0, limit, taper)
    scale = np.max(np.abs(XF0), axis=0)
    np.testing.assert_allclose(U, U0, rtol=0, atol=1e-12)          # measured <= 2e-14
    np.testing.assert_allclose(XF / scale, XF0 / scale, rtol=0, atol=1e-12)
    np.testing.assert_allclose(XP / scale, XP0 / scale, rtol=0, atol=1e-12)
    assert 100 < np.sum(np.abs(U) == 1.0) < n / 2         # saturation exercised, not all
    if limit == 0.004:                                     # and the guard
        free = np.clip(-(XF @ K), -1.0, 1.0)
        assert np.sum(np.abs(U - free) > 1e-6) > 50


def test_update_then_predict_is_step_and_predict_takes_the_applied_command(kf_b100):
    from seat_control.kalman import SteadyStateKalman
    kd = kf_b100
    rng = np.random.default_rng(4)
    a = SteadyStateKalman(kd, LQR)
    b = SteadyStateKalman(kd, LQR)
    for _ in range(50):
        y = rng.normal(size=kd.n_outputs) * kd.noise_rms * 10
        u = a.step(y)
        xf = b.update(y)
        assert xf is b.x_filt and b.command() == u
        b.predict(u)
        np.testing.assert_array_equal(a.x_pred, b.x_pred)
    # the plant held another command (fail-passive): the prediction uses that one
    y = rng.normal(size=kd.n_outputs) * kd.noise_rms
    b.update(y)
    b.predict(0.0)
    np.testing.assert_allclose(b.x_pred, kd.A @ b.x_filt, rtol=1e-12, atol=1e-15)
    b.reset()
    np.testing.assert_array_equal(b.x_pred, kd.initial_estimate())


def test_stroke_guard_acts_on_the_estimated_stroke(kf_b100):
    """With stroke_limit_m set, a command pushing the seat on toward its end stop is cut
    when the *estimated* stroke is past the taper (and 0 beyond the limit); off (0) or with
    the estimate inside the taper, the command is the unguarded one."""
    from seat_control.kalman import SteadyStateKalman
    kd = kf_b100
    K = np.zeros(kd.n_states)
    K[1] = -10.0                                           # u = +10 z1dot: extend further
    for stroke, expect_cut in ((0.0055, True), (0.0070, True), (0.0030, False)):
        x0 = np.zeros(kd.n_states)
        x0[0], x0[1] = stroke, 0.05                        # stroke z1 - z2, extending
        y = kd.C @ x0                                      # readings that confirm it
        free = SteadyStateKalman(kd, K, stroke_limit_m=0.0, x_hat0=x0)
        guarded = SteadyStateKalman(kd, K, stroke_limit_m=0.006, stroke_taper=0.8, x_hat0=x0)
        u_free, u = free.step(y), guarded.step(y)
        est = guarded.x_filt[0] - guarded.x_filt[2]
        assert est == pytest.approx(stroke, abs=1e-9)
        assert u_free == pytest.approx(0.5, abs=1e-6)
        assert u == pytest.approx(_ref_guard(u_free, est, 0.006, 0.8), abs=1e-12)
        if expect_cut:
            assert u < u_free - 0.05
            assert u == pytest.approx(max(0.0, (0.006 - stroke) / (0.006 * 0.2)), abs=1e-3)
        else:
            assert u == u_free
        # the guard changes the command, and with it the prediction
        assert (np.max(np.abs(free.x_pred - guarded.x_pred)) > 0) == expect_cut
    # the attributes are live: a changed limit acts at the next step
    x0 = np.zeros(kd.n_states)
    x0[0], x0[1] = 0.0055, 0.05
    g = SteadyStateKalman(kd, K, x_hat0=x0)                # default limit 0.05: not near
    assert g.step(kd.C @ x0) == pytest.approx(0.5, abs=1e-6)
    g.reset(x0)
    g.stroke_limit_m = 0.006
    assert g.step(kd.C @ x0) < 0.45
    g.stroke_limit_m = 0                                   # an int is stored as a float
    assert type(g.stroke_limit_m) is float and type(g.kernel_args()[11]) is float
    with pytest.raises(EstimatorError, match="stroke_taper must be"):
        g.stroke_taper = math.nan
    assert g.stroke_taper == 0.8


def test_a_redesign_reaches_the_filter_through_set_gain(kf_b100):
    """set_gain swaps the gain the next step feeds back (as the controller node's redesign
    worker does), copies it (the caller's array may change afterwards) and keeps the old
    gain when the new one is bad."""
    from seat_control.kalman import SteadyStateKalman
    kd = kf_b100
    rng = np.random.default_rng(8)
    x0 = rng.normal(size=kd.n_states) * 1e-3
    y = np.ascontiguousarray(kd.C @ x0)
    K1 = gain_on_estimate(LQR, kd.n_states)
    K2 = gain_on_estimate(design_lqg(), kd.n_states)
    from seat_control.level import OFF
    kf = SteadyStateKalman(kd, LQR, x_hat0=x0, stroke_limit_m=0.0, level=OFF)
    np.testing.assert_array_equal(kf.K, K1)
    u1 = kf.step(y)
    assert u1 == pytest.approx(saturate(-float(K1 @ kf.x_filt)), abs=1e-12)
    mine = K2.copy()
    kf.set_gain(mine)
    mine[:] = 1e6                                          # not the filter's gain any more
    np.testing.assert_array_equal(kf.K, K2)
    u2 = kf.step(y)
    assert u2 == pytest.approx(saturate(-float(K2 @ kf.x_filt)), abs=1e-12)
    assert abs(u2 - saturate(-float(K1 @ kf.x_filt))) > 1e-6
    for bad in ([1.0, 2.0], [np.nan] * 7):
        with pytest.raises(EstimatorError):
            kf.set_gain(bad)
        np.testing.assert_array_equal(kf.K, K2)
    # the compiled loop's arguments carry the gain in use
    assert kf.kernel_args()[4] is kf.K
    # no gain: estimate only
    assert SteadyStateKalman(kd).step(y) == 0.0


def test_the_offline_closed_loop_steps_the_same_object(kf_b100):
    """simulate_estimated's compiled loop and SteadyStateKalman.step, fed the loop's own
    measurements, give the same commands and estimates, bit for bit."""
    from seat_control.kalman import SteadyStateKalman
    kd = kf_b100
    z = _drive("C", 80.0, 40.0, seed=3)
    x0 = equilibrium_state(z[0])
    runs = []
    for kw in ({}, {"stroke_limit_m": 0.002, "stroke_taper": 0.5}):   # stroke up to 3.7 mm
        tr = simulate_estimated(MODEL, kd, LQR, z, x0, seed=5, **kw)
        kf = SteadyStateKalman(kd, LQR, **kw)
        u = np.array([kf.step(np.ascontiguousarray(y)) for y in tr.y])
        np.testing.assert_array_equal(u, tr.u)
        np.testing.assert_array_equal(kf.x_filt, tr.x_hat[-1])
        runs.append(tr.u)
    assert np.max(np.abs(runs[1] - runs[0])) > 0.05        # the 2 mm guard acted offline


def test_steady_state_kalman_bad_inputs(kf_b100):
    from seat_control.kalman import SteadyStateKalman
    with pytest.raises(EstimatorError, match="design must be a KalmanDesign"):
        SteadyStateKalman(object())
    with pytest.raises(EstimatorError, match="stroke_limit_m must be a finite number >= 0"):
        SteadyStateKalman(kf_b100, stroke_limit_m=-0.1)
    with pytest.raises(EstimatorError, match=r"stroke_taper must be a finite number in \[0, 1\]"):
        SteadyStateKalman(kf_b100, stroke_taper=1.5)
    with pytest.raises(EstimatorError, match="x_hat0 must be 11 finite values"):
        SteadyStateKalman(kf_b100, x_hat0=np.zeros(3))
    with pytest.raises(EstimatorError, match="gain K must have 7 or 9 or 11 values, got 3"):
        SteadyStateKalman(kf_b100, [1.0, 2.0, 3.0])
    with pytest.raises(EstimatorError, match="kf_update: shapes"):
        SteadyStateKalman(kf_b100, LQR).step(np.zeros(2))
    with pytest.raises(EstimatorError, match="x_hat0 must have shape"):
        simulate_estimated(MODEL, kf_b100, LQR, np.zeros(10), x_hat0=np.zeros(3))


def test_measurement_matcher_assembles_sets_by_stamp():
    from seat_control.kalman import MeasurementMatcher
    m = MeasurementMatcher(3, depth=4)
    out = np.zeros(3)
    assert m.pop(out) is None
    # samples of two stamps, interleaved and out of order; a set completes on its last slot
    assert not m.put(0, 2000, 1.0)
    assert not m.put(2, 1000, 0.3)
    assert not m.put(1, 2000, 2.0)
    assert not m.put(0, 1000, 0.1)
    assert not m.put(1, 1000, np.nan)                      # a non-finite sample: ignored
    assert m.put(1, 1000, 0.2)
    assert m.pending() == 2
    assert m.pop(out) == 1000
    np.testing.assert_array_equal(out, [0.1, 0.2, 0.3])
    assert m.pop(out) is None                              # 2000 is still partial
    assert m.put(2, 2000, 3.0)
    assert m.put(0, 3000, 7.0) is False
    assert m.pop(out) == 2000 and out.tolist() == [1.0, 2.0, 3.0]
    # a newer complete set makes an older partial one stale: it is dropped
    for i, v in enumerate((4.0, 5.0, 6.0)):
        m.put(i, 4000, v)
    assert m.pop(out) == 4000 and out.tolist() == [4.0, 5.0, 6.0]
    assert m.dropped == 1 and m.pending() == 0 and m.complete == 3
    # late samples of a stamp handed out are refused (but are the slot's newest value)
    assert not m.put(0, 3000, 8.0) and m.late == 1 and m.pending() == 0
    assert m.latest == [8.0, 5.0, 6.0]


def test_measurement_matcher_take_for_a_given_stamp():
    from seat_control.kalman import MeasurementMatcher
    m = MeasurementMatcher(3, depth=3)
    out = np.zeros(3)
    m.put(1, 10, 0.5)
    assert m.take(10, out) == -1                           # slots 0, 2 never seen
    for i, v in enumerate((1.0, 2.0, 3.0)):
        m.put(i, 20, v)
    assert m.take(20, out) == 0 and out.tolist() == [1.0, 2.0, 3.0]
    m.put(0, 30, 1.5)
    m.put(1, 31, 9.0)                                      # another stamp: not stamp 30's
    assert m.take(30, out) == 2 and out.tolist() == [1.5, 9.0, 3.0]   # held from latest
    assert m.held == 2 and m.pending() == 1                # 31 waits for its own take
    assert m.take(31, out) == 2 and out.tolist() == [1.5, 9.0, 3.0]
    # depth: a fourth pending stamp evicts the oldest pending set
    before = m.dropped
    for t in (40, 41, 42, 43):
        m.put(0, t, float(t))
    assert m.pending() == 3 and m.dropped == before + 1
    assert m.take(43, out) == 2 and m.pending() == 0 and m.dropped == before + 3
    with pytest.raises(EstimatorError, match="slot must be in"):
        m.put(3, 50, 1.0)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(EstimatorError, match="n_slots must be an integer > 0"):
            MeasurementMatcher(bad)


@pytest.mark.slow
def test_kalman_module_does_not_import_rclpy():
    import subprocess
    import sys
    code = "import sys, seat_control.kalman, seat_control.closed_loop_est; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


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
    from seat_study.estimation import (ESTIMATION_KEYS, VARIANTS, aggregate_estimation,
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
    from seat_study.errors import StudyError
    from seat_study.estimation import run_estimation_comparison

    with pytest.raises(StudyError, match=match):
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

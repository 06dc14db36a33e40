"""The constrained MPC (seat_control/mpc.py) against independent references.

* The step cost of the Van Loan discretisation against direct numerical quadrature of the
  continuous cost along the exact ZOH trajectory.
* With no limit active, the QP's first input equals the discrete LQR of the same cost. The
  reference gain comes from a second algorithm: the Riccati difference equation iterated to
  convergence in plain numpy (not python-control's DARE solver, which the design uses).
* That discrete LQR tends to the continuous design (python-control's ``lqr``, the product's
  ``lqr``) at first order in the step.
* On a hump that drives the LQR past the stroke end stop (a worn seat), the MPC keeps the
  stroke within it; its command stays within [-1, 1] everywhere.
* In real time a solve over budget gives exactly the LQR command, and is counted.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from seat_control.closed_loop import simulate
from seat_control.controllers import feedback_command, make_controller
from seat_control.lqr import PAPER_WEIGHTS
from seat_control.mpc import MpcLaw, MpcSettings, design_mpc, discretize_cost
from seat_sim.discrete import discretize
from seat_sim.model import continuous_model, equilibrium_state
from seat_sim.params import TABLE1

MODEL = discretize()


@pytest.fixture(scope="module")
def design():
    return design_mpc()


def _riccati_by_iteration(A, B, Q, R, N, steps=20000):
    """Discrete LQR gain with cross term by the Riccati difference equation, iterated."""
    P = Q.copy()
    for _ in range(steps):
        S = R + B.T @ P @ B
        K = np.linalg.solve(S, B.T @ P @ A + N.T)
        P_next = Q + A.T @ P @ A - (A.T @ P @ B + N) @ K
        if np.max(np.abs(P_next - P)) <= 1e-15 * np.max(np.abs(P)):
            return K.reshape(-1)
        P = P_next
    return K.reshape(-1)


def test_the_step_cost_equals_the_integral_of_the_continuous_cost():
    ss = continuous_model()
    Q = ss.C.T @ PAPER_WEIGHTS.Qy @ ss.C
    R = PAPER_WEIGHTS.Qu
    dt = 0.005
    Ad, Bd, Qd, Rd, Nd = discretize_cost(ss.A, ss.B, Q, R, dt)
    n = ss.A.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n], Aa[:n, n:] = ss.A, ss.B
    Qa = np.zeros((n + 1, n + 1))
    Qa[:n, :n], Qa[n:, n:] = Q, R
    W, _err = quad_vec(lambda t: expm(Aa.T * t) @ Qa @ expm(Aa * t), 0.0, dt, epsabs=0,
                       epsrel=1e-12)
    np.testing.assert_allclose(Qd, W[:n, :n], rtol=1e-9, atol=1e-12 * np.max(np.abs(W)))
    np.testing.assert_allclose(Nd, W[:n, n:], rtol=1e-9, atol=1e-12 * np.max(np.abs(W)))
    np.testing.assert_allclose(Rd, W[n:, n:], rtol=1e-12)
    # and the model part is the plant's own ZOH discretisation at that step
    np.testing.assert_allclose(Ad, discretize(dt_s=dt).Ad, rtol=0, atol=1e-13)
    np.testing.assert_allclose(Bd[:, 0], discretize(dt_s=dt).Bd, rtol=0, atol=1e-13)


def test_with_no_limit_active_the_mpc_is_the_discrete_lqr(design):
    ss = continuous_model()
    Q = ss.C.T @ PAPER_WEIGHTS.Qy @ ss.C
    Ad, Bd, Qd, Rd, Nd = discretize_cost(ss.A, ss.B, Q, PAPER_WEIGHTS.Qu,
                                         design.settings.step_s)
    K_ref = _riccati_by_iteration(Ad, Bd, Qd, Rd, Nd)
    np.testing.assert_allclose(design.Kd, K_ref, rtol=1e-9, atol=0)
    law = MpcLaw(design)
    rng = np.random.default_rng(7)
    scale = np.array([2e-3, 2e-2, 2e-3, 2e-2, 1e-3, 2e-2, 20.0])   # small: no limit reached
    checked = 0
    for _ in range(500):
        x = rng.normal(size=7) * scale
        u = law.command(x)
        assert law.stroke_active == 0 and law.fallbacks == 0
        want = -float(K_ref @ x)
        assert abs(want) < 1.0
        assert u == pytest.approx(want, rel=1e-9, abs=1e-12)
        checked += 1
    assert checked == 500 and law.solves == 500


def test_the_discrete_lqr_tends_to_the_continuous_design_at_first_order():
    K = make_controller("lqr").K                # python-control's continuous ARE
    diffs = []
    for step in (0.004, 0.002, 0.001):
        d = design_mpc(settings=MpcSettings(step_s=step, horizon=4))
        np.testing.assert_allclose(d.K_lqr, K, rtol=0, atol=0)
        diffs.append(np.max(np.abs(d.Kd - K)) / np.max(np.abs(K)))
    assert diffs[-1] < 0.01                     # at the loop's own 1 ms: within 1 %
    for a, b in zip(diffs, diffs[1:]):
        assert b / a == pytest.approx(0.5, abs=0.05)       # halves with the step


def _speed_bump(height_m, length_m, speed_kmh, duration_s=5.0, at_m=1.0):
    """A circular-arc bump under the tyre, sampled at 1 kHz (geometry only, no product code):
    the arc through the two ends and the crown, radius (L^2/4 + h^2) / (2 h)."""
    t = np.arange(int(round(duration_s / 1e-3))) * 1e-3
    s = t * speed_kmh / 3.6 - at_m
    r = (length_m ** 2 / 4 + height_m ** 2) / (2 * height_m)
    inside = (s >= 0) & (s <= length_m)
    return np.where(inside, np.sqrt(np.clip(r * r - (s - length_m / 2) ** 2, 0, None))
                    - (r - height_m), 0.0)


@pytest.mark.parametrize("wear", [0.8, 0.75])
def test_on_a_hump_that_drives_the_lqr_into_the_end_stop_the_mpc_keeps_the_stroke(
        design, wear):
    """A 100 mm round-top hump, 3.7 m long, at 30 km/h, on a worn seat (k1 and c1 at 80 %
    and 75 % of Table 1, as in the study's wear sweep; both controllers designed on the new
    seat): the LQR goes past the 50 mm end stop, with its stroke guard and without; the MPC
    does not."""
    zeta = _speed_bump(0.1, 3.7, 30.0)
    plant = discretize(TABLE1.with_(k1=TABLE1.k1 * wear, c1=TABLE1.c1 * wear))
    x0 = equilibrium_state(0.0)
    limit = design.settings.stroke_limit_m
    stroke = lambda tr: np.max(np.abs(tr.x[:, 0] - tr.x[:, 2]))  # noqa: E731
    lqr = make_controller("lqr")
    guarded = stroke(simulate(plant, lqr, zeta, x0))
    bare = stroke(simulate(plant, replace(lqr, stroke_limit_m=0.0), zeta, x0))
    law = MpcLaw(design)
    mpc = simulate(plant, law, zeta, x0)
    assert bare > limit and guarded > limit                     # the LQR hits the end stop
    assert stroke(mpc) <= limit                                 # the MPC does not
    assert law.stroke_active > 0                                # because its limit acted
    assert np.max(np.abs(mpc.u)) <= 1.0
    # the overshoot beyond the MPC's own prediction bound (limit - margin), reported
    inner = limit - design.settings.stroke_margin_m
    overshoot = max(0.0, stroke(mpc) - inner)
    print(f"\nseat wear {wear:.0%}, 100 mm x 3.7 m hump at 30 km/h: stroke LQR "
          f"{bare * 1e3:.1f} mm ({guarded * 1e3:.1f} mm with its guard), MPC "
          f"{stroke(mpc) * 1e3:.1f} mm (end stop {limit * 1e3:.0f} mm; "
          f"{overshoot * 1e3:.1f} mm beyond its {inner * 1e3:.0f} mm prediction bound); "
          f"MPC steps at its limit: {law.stroke_active}")


def test_in_real_time_a_solve_over_budget_gives_the_lqr_command(design):
    slow = replace(design, settings=replace(design.settings, time_budget_s=1e-12))
    law = MpcLaw(slow, realtime=True)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.normal(size=7) * np.array([5e-3, 5e-2, 5e-3, 5e-2, 2e-3, 5e-2, 50.0])
        assert law.command(x) == float(feedback_command(design.K_lqr, x, 0.05, 0.8))
    assert law.fallbacks == law.solves == 20
    # offline (the default) the budget does not apply: results do not depend on the machine
    offline = MpcLaw(slow)
    offline.command(np.zeros(7))
    assert offline.fallbacks == 0


def test_a_non_finite_state_gives_zero_and_bad_settings_are_refused():
    from seat_control.errors import DesignError
    law = MpcLaw(design_mpc(settings=MpcSettings(horizon=4)))
    assert law.command(np.full(7, np.nan)) == 0.0
    with pytest.raises(DesignError, match="mpc horizon must be an integer in 1..200"):
        MpcSettings(horizon=0)
    with pytest.raises(DesignError, match="mpc step_s must be a finite number > 0"):
        MpcSettings(step_s=float("nan"))
    with pytest.raises(DesignError, match="stroke_margin_m must be >= 0 m and below"):
        MpcSettings(stroke_margin_m=0.06)


def test_with_the_kalman_estimator_the_mpc_acts_on_the_estimate():
    """``estimator: kalman``: u[k] is the MPC's command for the filter's estimate of the 7
    plant states at k (not for the true state), as the controller node computes it."""
    from seat_study.engine import Scenario
    from seat_study.estimation import estimated_drive
    tr = estimated_drive(Scenario(road_class="C", speed_kmh=60, controller="mpc",
                                  distance_m=20.0), noise=True)
    from seat_control.level import LevelReference
    law = MpcLaw(design_mpc(), level=LevelReference())     # the drive's law, from rest
    on_estimate = np.array([law.command(np.ascontiguousarray(xh[:7])) for xh in tr.x_hat])
    np.testing.assert_allclose(tr.u, on_estimate, rtol=1e-9, atol=1e-12)
    law.reset()
    on_truth = np.array([law.command(np.ascontiguousarray(x)) for x in tr.x])
    assert np.max(np.abs(tr.u - on_truth)) > 1e-3          # the estimate is not the state


def test_with_the_stroke_limit_off_the_mpc_is_the_unconstrained_lqr(design):
    """stroke_limit_m = 0 is the guard's "off": no stroke constraint (not a 0 mm stroke)."""
    law = MpcLaw(design)
    law.stroke_limit_m = 0.0
    x = np.array([1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])      # a 1 mm stroke, at rest
    assert law.command(x) == pytest.approx(-float(design.Kd @ x), rel=1e-9)
    assert law.stroke_active == 0
    law.stroke_limit_m = 0.004                     # below twice the margin: half of it
    assert law.stroke_bound_m() == pytest.approx(0.002)


def test_an_explicit_gain_cannot_be_the_mpc_or_the_pid():
    from seat_control.errors import DesignError
    K = make_controller("lqr").K
    for name in ("mpc", "pid"):
        with pytest.raises(DesignError, match=f"an explicit gain K is a state feedback: it "
                                              f"cannot be the {name} controller"):
            make_controller(name, K=K)
    with pytest.raises(DesignError, match="stroke_penalty_quadratic must be > 0"):
        MpcSettings(stroke_penalty_quadratic=0.0)

"""LQR by Bryson's rule: independent Riccati check, the paper's K, controller presets."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from seat_control.controllers import CONTROLLERS, make_controller, saturate
from seat_control.errors import DesignError
from seat_control.lqr import PAPER_K, BrysonWeights, design_lqr
from seat_sim import TABLE1, continuous_model


def test_gain_agrees_with_an_independent_riccati_solution():
    ss = continuous_model(TABLE1)
    # Bryson's rule by hand (eq. 18-19): q_i = alpha_i^2 / y_i,max^2, gamma = delta^2 / u_max^2
    q = np.array([0.4243**2 / 0.05**2, 0.4243**2 / 0.5**2, 0.8**2 / 5.0**2])
    Q = ss.C.T @ np.diag(q) @ ss.C
    R = np.array([[1.0]])
    S = solve_continuous_are(ss.A, ss.B, Q, R)
    K_ref = (np.linalg.solve(R, ss.B.T @ S)).ravel()
    d = design_lqr()
    np.testing.assert_allclose(d.K, K_ref, rtol=1e-6)
    # the Riccati residual of the design (eq. 14) is zero
    res = ss.A.T @ d.S + d.S @ ss.A - d.S @ ss.B @ ss.B.T @ d.S + Q
    assert np.max(np.abs(res)) < 1e-6 * np.max(np.abs(Q))


def test_gain_value_and_difference_from_printed_eq22():
    K = design_lqr().K
    # DESIGN.md section 4: the correct model gives K ~ [-13.38, 0.234, 22.47, 0.581, 1.427, ...]
    np.testing.assert_allclose(K[:5], [-13.38, 0.234, 22.47, 0.581, 1.427], rtol=2e-3)
    # The printed K (eq. 22) is NOT what the equations give: the first gain differs by > 10 %
    assert abs(K[0] - PAPER_K[0]) / abs(PAPER_K[0]) > 0.10


def test_closed_loop_is_stable_for_both_gains():
    ss = continuous_model(TABLE1)
    for K in (design_lqr().K, PAPER_K):
        eig = np.linalg.eigvals(ss.A - ss.B @ K[None, :])
        assert np.all(eig.real < 0)


def test_controller_presets():
    assert set(CONTROLLERS) == {"lqr", "lqr-paper", "mpc", "pid", "skyhook", "lqg", "passive"}
    assert not make_controller("passive").active
    np.testing.assert_array_equal(make_controller("lqr-paper").K, PAPER_K)
    sky = make_controller("skyhook", skyhook_c=1300.0)
    assert sky.command(np.array([0, -0.5, 0, 0, 0, 0, 0.0])) == pytest.approx(1.0)  # 650 N cap
    assert sky.command(np.array([0, 0.1, 0, 0, 0, 0, 0.0])) == pytest.approx(-0.2)


def test_saturation_and_nan():
    assert saturate(5.0) == 1.0 and saturate(-5.0) == -1.0 and saturate(0.3) == 0.3
    assert saturate(float("nan")) == 0.0
    law = make_controller("lqr")
    assert law.command(np.array([0, 10.0, 0, 0, 0, 0, 0])) == -1.0   # saturated, stroke 0


@pytest.mark.parametrize("kwargs,match", [
    (dict(y_max=(0.0, 0.5, 5.0)), r"y_max_displacement_m must be a finite number > 0, got 0"),
    (dict(y_max=(0.05, -0.5, 5.0)), r"y_max_velocity_m_s must be a finite number > 0"),
    (dict(y_max=(0.05, 0.5, float("inf"))), r"y_max_acceleration_m_s2 must be a finite"),
    (dict(alpha=(0.4, float("nan"), 0.8)), r"alpha\[1\] must be a finite number"),
    (dict(delta=0.0), r"delta must be a finite number > 0"),
])
def test_bad_weights_are_refused(kwargs, match):
    with pytest.raises(DesignError, match=match):
        BrysonWeights(**kwargs)


def test_bad_controller_inputs_are_refused():
    with pytest.raises(DesignError, match="unknown controller 'pdi'"):
        make_controller("pdi")
    with pytest.raises(DesignError, match="gain K must have 7 values"):
        make_controller("lqr", K=[1, 2, 3])
    with pytest.raises(DesignError, match="gain K must be finite"):
        make_controller("lqr", K=[1, 2, 3, 4, 5, 6, float("nan")])


def test_stroke_guard_tapers_only_the_command_toward_the_end_stop():
    from seat_control.controllers import stroke_guard
    lim = 0.05
    assert stroke_guard(1.0, 0.0, lim, 0.8) == 1.0                 # far from the stops
    assert stroke_guard(1.0, 0.045, lim, 0.8) == pytest.approx(0.5)  # halfway in the taper
    assert stroke_guard(1.0, 0.05, lim, 0.8) == 0.0                # at the stop: no push
    assert stroke_guard(1.0, 0.07, lim, 0.8) == 0.0                # beyond it
    assert stroke_guard(-1.0, 0.049, lim, 0.8) == -1.0             # pulling away is allowed
    assert stroke_guard(-1.0, -0.045, lim, 0.8) == pytest.approx(-0.5)
    assert stroke_guard(0.7, 0.07, 0.0, 0.8) == 0.7                # limit 0 disables it


def test_stroke_protection_on_a_d_road_with_an_aggressive_gain():
    from seat_study.engine import Scenario, run_scenario
    out = {}
    for lim in (0.05, 0.0):
        r = run_scenario(Scenario(road_class="D", speed_kmh=60, controller="skyhook",
                                  skyhook_c=8000.0, stroke_limit_m=lim))
        stroke = r.trajectory.x[:, 0] - r.trajectory.x[:, 2]
        outward = r.trajectory.u * np.sign(stroke)        # > 0: pushing toward the stop
        near = np.abs(stroke) >= 0.045
        out[lim] = (near.sum(), outward[near].max(initial=0.0), np.abs(stroke).max())
    n_near, push_near, _ = out[0.0]
    assert n_near > 50 and push_near > 0.9                 # unguarded: drives into the stop
    n_g, push_g, s_max_g = out[0.05]
    assert push_g <= 0.5 + 1e-9                            # guarded: at most the taper cap
    assert s_max_g <= out[0.0][2]


def test_printed_k_is_bryson_with_alpha_unsquared():
    # docs/fidelity.md: eq. (22) is reproduced when eq. (18) uses alpha_i, not alpha_i^2
    K = design_lqr(alpha_squared=False).K
    np.testing.assert_allclose(K, PAPER_K, rtol=2e-3, atol=5e-5)


def test_an_explicit_gain_that_destabilises_the_seat_is_refused():
    """The pole check against a time simulation of the discrete loop (no saturation): with
    the paper's K a small initial stroke decays; with -5 K it grows without bound."""
    from seat_sim import discretize

    m = discretize(TABLE1, 1e-3)

    def peak_after(K, seconds=2.0):
        x = np.zeros(7)
        x[0] = 1e-3                               # 1 mm seat offset
        for _ in range(int(seconds / 1e-3)):
            x = m.Ad @ x + (m.Bd * float(-K @ x)).ravel()
        return float(np.max(np.abs(x[:6])))

    assert peak_after(PAPER_K) < 1e-3             # decays
    assert peak_after(-5 * PAPER_K) > 1.0         # 1 mm became more than 1 m: unstable
    make_controller("lqr", K=PAPER_K)             # accepted
    with pytest.raises(DesignError, match=r"does not stabilise the seat.*real part \+"):
        make_controller("lqr", K=-5 * PAPER_K)


def test_the_design_holds_for_any_seat_mass():
    """C'Qy C lost its bit-exact symmetry for m1 = 130 kg and python-control refused it."""
    from seat_sim.params import TABLE1
    for m1 in (60.0, 100.0, 130.0, 150.0):
        K = make_controller("lqr", TABLE1.with_(m1=m1)).K
        assert np.all(np.isfinite(K))

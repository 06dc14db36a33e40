"""Plant model: Table 2, the structure of eqs. (1)-(4), exact ZOH, tyre force, validation."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from seat_sim import BusSeatParams, ParameterError, TABLE1, continuous_model, discretize
from seat_sim.model import FA, Z1, Z1D, Z3, Z3D, damped_natural_frequencies_hz
from seat_sim.tyre import dynamic_tyre_force_n, lost_contact, total_tyre_force_n


def test_table2_damped_natural_frequencies_to_4_decimals():
    # Paper, Table 2: 1.2791, 2.1403, 9.4987 Hz
    f = damped_natural_frequencies_hz(TABLE1)
    np.testing.assert_allclose(np.round(f, 4), [1.2791, 2.1403, 9.4987], atol=0, rtol=0)


def test_model_matches_newton_equations_at_a_random_state():
    # Evaluate eqs. (1)-(4) by hand (independent of the matrix assembly) at a random point.
    rng = np.random.default_rng(3)
    x = rng.normal(size=7) * [0.01, 0.1, 0.01, 0.1, 0.01, 0.1, 100.0]
    u, zeta = 0.37, 0.004
    p = TABLE1
    z1, z1d, z2, z2d, z3, z3d, fa = x
    acc1 = (-p.c1 * (z1d - z2d) - p.k1 * (z1 - z2) + fa) / p.m1
    acc2 = (-p.c2 * (z2d - z3d) - p.k2 * (z2 - z3) + p.c1 * (z1d - z2d) + p.k1 * (z1 - z2) - fa) / p.m2
    acc3 = (-p.k3 * (z3 - zeta) + p.c2 * (z2d - z3d) + p.k2 * (z2 - z3)) / p.m3
    fad = -fa / p.Ta + p.ka / p.Ta * u
    expected = [z1d, acc1, z2d, acc2, z3d, acc3, fad]
    ss = continuous_model(p)
    xdot = ss.A @ x + ss.B[:, 0] * u + ss.H[:, 0] * zeta
    np.testing.assert_allclose(xdot, expected, rtol=1e-12, atol=1e-12)
    # The output row 3 is the seat acceleration (eq. 10 incl. the +Fa/m1 term)
    assert ss.C[2] @ x == pytest.approx(acc1, rel=1e-12)


def test_printed_eq9_typos_are_not_in_our_matrices():
    ss = continuous_model(TABLE1)
    p = TABLE1
    assert ss.A[Z1D, FA] == pytest.approx(1 / p.m1)          # printed row 2 lacks +1/m1
    assert ss.A[3, Z1] == pytest.approx(p.k1 / p.m2)         # printed row 4 swaps k1/k2
    assert ss.B[FA, 0] == pytest.approx(p.ka / p.Ta)         # printed B shows k3/m3
    assert ss.H[Z3D, 0] == pytest.approx(p.k3 / p.m3)        # printed H is all zeros


@pytest.mark.parametrize("dt", [1e-3, 5e-3, 0.02])
def test_zoh_matches_scipy_cont2discrete(dt):
    ss = continuous_model(TABLE1)
    Ad, Bd, *_ = cont2discrete((ss.A, np.hstack([ss.B, ss.H]), np.eye(7), np.zeros((7, 2))), dt,
                               method="zoh")
    dm = discretize(TABLE1, dt)
    np.testing.assert_allclose(dm.Ad, Ad, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(dm.Bd, Bd[:, 0], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(dm.Hd, Bd[:, 1], rtol=1e-10, atol=1e-13)


def test_zoh_step_matches_fine_ode_integration():
    # Independent reference: integrate the ODE with constant u and zeta over one 20 ms step.
    ss = continuous_model(TABLE1)
    dt, u, zeta = 0.02, 0.6, 0.01
    x0 = np.array([0.001, 0.0, -0.002, 0.01, 0.0, -0.05, 20.0])
    sol = solve_ivp(lambda t, x: ss.A @ x + ss.B[:, 0] * u + ss.H[:, 0] * zeta, (0, dt), x0,
                    rtol=1e-11, atol=1e-13, method="DOP853")
    dm = discretize(TABLE1, dt)
    np.testing.assert_allclose(dm.Ad @ x0 + dm.Bd * u + dm.Hd * zeta, sol.y[:, -1], rtol=1e-7,
                               atol=1e-10)


def test_tyre_force_sign_and_loss_of_contact():
    x = np.zeros(7)
    x[Z3] = 0.01  # wheel 10 mm above a flat road -> tyre unloads by k3 * 0.01
    assert dynamic_tyre_force_n(x, 0.0) == pytest.approx(-17000.0)
    assert total_tyre_force_n(x, 0.0) == pytest.approx(TABLE1.static_tyre_force_n - 17000.0)
    assert TABLE1.static_tyre_force_n == pytest.approx(4650 * 9.80665)
    x[Z3] = 0.05  # 85 kN unload > static 45.6 kN -> wheel lifts off
    assert bool(lost_contact(total_tyre_force_n(x, 0.0)))
    assert not bool(lost_contact(total_tyre_force_n(np.zeros(7), 0.0)))


@pytest.mark.parametrize("name,value,match", [
    ("m1", -80.0, r"parameter m1 .* must be > 0 kg, got -80"),
    ("Ta", 0.0, r"parameter Ta .* must be > 0 s, got 0"),
    ("k3", float("nan"), r"parameter k3 must be finite"),
    ("c1", -1.0, r"parameter c1 .* must be >= 0 N s/m, got -1"),
    ("ka", "abc", r"parameter ka must be a number"),
])
def test_non_physical_parameters_are_refused(name, value, match):
    with pytest.raises(ParameterError, match=match):
        BusSeatParams(**{name: value})


def test_unknown_parameter_and_bad_dt_are_refused():
    with pytest.raises(ParameterError, match="unknown plant parameter 'mass'"):
        TABLE1.with_(mass=3)
    with pytest.raises(ParameterError, match="dt_s must be a finite number > 0"):
        discretize(TABLE1, 0.0)


def test_equilibrium_state_is_a_fixed_point():
    from seat_sim.model import equilibrium_state
    dm = discretize(TABLE1, 1e-3)
    x = equilibrium_state(0.012)
    np.testing.assert_allclose(dm.Ad @ x + dm.Hd * 0.012, x, atol=1e-14)

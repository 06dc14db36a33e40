"""The road-level reference (seat_control.level): the filter against an independent
simulation of its transfer functions, and every controller blind to a road level and a grade
(a step of 5 and 10 cm, a 6 % grade held for 20 s), with the full state and on the Kalman
estimate, in the offline engine. The graph's lockstep drive over a step is in
tests/test_level_ros.py."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from seat_control.controllers import CONTROLLERS, LEVEL_CORNER_OWN, level_for, make_controller
from seat_control.errors import DesignError
from seat_control.level import DEFAULT_LEVEL_CORNER_HZ, LEVEL_DAMPING, LevelReference
from seat_control.level import level_relative, level_state
from seat_sim.model import equilibrium_state
from seat_study.engine import Scenario, road_samples, run_scenario
from seat_study.level import MEAN_STROKE_MAX_M, MEAN_U_MAX, RISE_EVENTS, rise_response

DT = 1e-3
INVARIANT = [c for c in CONTROLLERS if c not in ("lqr-paper", "passive")]


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")
def test_the_filter_is_its_transfer_function_held_at_each_step():
    """L and V of the discrete filter, driven by a step and a ramp of the wheel height, equal
    scipy's zero-order-hold simulation of (2 d w s + w^2)/(s^2 + 2 d w s + w^2) and
    w^2 s/(s^2 + 2 d w s + w^2) (a second algorithm), and track both without error."""
    ref = LevelReference()
    Af, Bf = ref.matrices()
    w, d = 2 * math.pi * DEFAULT_LEVEL_CORNER_HZ, LEVEL_DAMPING
    den = [1.0, 2 * d * w, w * w]
    n = 30_000
    t = np.arange(n) * DT
    for src in (np.where(t >= 1.0, 0.05, 0.0), 0.6 * np.clip(t - 1.0, 0.0, None)):
        s = level_state(ref)
        s[:] = (0.0, 0.0, 1.0)                                # started at rest, level 0
        x, xc = np.zeros(7), np.zeros(7)
        L, V = np.empty(n), np.empty(n)
        for k in range(n):
            L[k], V[k] = s[0], s[1]
            x[4] = src[k]
            level_relative(Af, Bf, s, x, xc)
        sysL = signal.cont2discrete(([2 * d * w, w * w], den), DT, "zoh")
        sysV = signal.cont2discrete(([w * w, 0.0], den), DT, "zoh")
        Lr = signal.dlsim((sysL[0].ravel(), sysL[1], DT), src)[1].ravel()
        Vr = signal.dlsim((sysV[0].ravel(), sysV[1], DT), src)[1].ravel()
        np.testing.assert_allclose(L, Lr, atol=1e-12)
        np.testing.assert_allclose(V, Vr, atol=1e-12)
        # type 2: no steady-state error, but for the half step by which a held input lags
        lag = 0.6 * DT / 2 if src[-1] != src[-2] else 0.0
        assert abs(src[-1] - L[-1] - lag) < 1e-6
    assert V[-1] == pytest.approx(0.6, abs=1e-6)           # the ramp's rate


def test_off_passes_the_state_through_unchanged():
    ref = LevelReference(0.0)
    Af, Bf = ref.matrices()
    s = level_state(ref)
    x = np.arange(1.0, 10.0)
    out = np.zeros(9)
    level_relative(Af, Bf, s, x, out)
    assert np.array_equal(out, x) and s.tolist() == [0.0, 0.0, -1.0]


def test_a_bad_state_does_not_reach_the_level():
    ref = LevelReference()
    Af, Bf = ref.matrices()
    s = level_state(ref)
    out = np.zeros(7)
    level_relative(Af, Bf, s, np.full(7, 0.1), out)
    before = s.copy()
    bad = np.full(7, 0.1)
    bad[3] = math.nan
    level_relative(Af, Bf, s, bad, out)
    assert np.array_equal(s, before) and math.isnan(out[3])


@pytest.mark.parametrize("corner", [-0.1, 1.5, math.nan, True])
def test_bad_corner_is_refused(corner):
    with pytest.raises(DesignError, match=r"level_corner_hz must be a number in \[0, 1\] Hz"):
        LevelReference(corner)


def test_each_controller_has_its_own_corner_by_default():
    """None and -1 (the node's default) give a law its own corner: 0.15 Hz, the PID's lower
    (its level cost, docs/controllers.md); the paper's law and the passive seat none; an
    explicit corner wins; a negative corner other than -1 is refused."""
    for name in CONTROLLERS:
        own = level_for(name).corner_hz
        assert level_for(name, LEVEL_CORNER_OWN).corner_hz == own
        if name in ("lqr-paper", "passive"):
            assert own == 0.0 and level_for(name, 0.3).corner_hz == 0.0
        else:
            assert own == (0.135 if name == "pid" else DEFAULT_LEVEL_CORNER_HZ)
            assert level_for(name, 0.3).corner_hz == 0.3
    assert make_controller("pid").level.corner_hz == 0.135
    with pytest.raises(DesignError, match="level_corner_hz"):
        level_for("pid", -0.5)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_constant_road_level_changes_no_command(name):
    """The same road 2 m higher (and the bus on it): every controller but the paper's gives
    the same commands to round-off; the paper's pushes by sum(K_z) = 14 per metre."""
    sc = Scenario(road_class="B", speed_kmh=80, distance_m=60.0, controller=name)
    z = road_samples(sc)
    a = run_scenario(sc, z)
    b = run_scenario(sc, z + 2.0)
    if name in INVARIANT or name == "passive":
        np.testing.assert_allclose(b.trajectory.u, a.trajectory.u, rtol=0, atol=1e-9)
    else:                            # -2 m x sum(K_z) = -28: pinned at the actuator's limit
        K = make_controller(name).K
        assert -2.0 * (K[0] + K[2] + K[4]) < -20
        assert np.mean(b.trajectory.u) < -0.9 and np.max(np.abs(a.trajectory.u)) < 0.5


def _check(name: str, label: str, estimator: str = "none") -> None:
    mean_u, stroke = rise_response(name, label, estimator=estimator)
    print(f"\n{name:8s} {estimator:6s} {label:10s} mean u {mean_u:+.4f}, "
          f"stroke {stroke * 1e3:+.3f} mm")
    assert abs(mean_u) < MEAN_U_MAX, (name, label, mean_u)
    assert abs(stroke) < MEAN_STROKE_MAX_M, (name, label, stroke)


@pytest.mark.parametrize("label", list(RISE_EVENTS))
@pytest.mark.parametrize("name", [pytest.param(c, marks=pytest.mark.slow) if c == "mpc"
                                  else c for c in INVARIANT])
def test_full_state_controllers_let_go_of_a_rise_of_the_road(name, label):
    """After a 5 and a 10 cm step (the 5 s from 4 s after it) and on a 6 % grade held for
    20 s (the 5 s after that), the mean command is under 0.03 and the mean stroke under
    2 mm: the controller does not push against the new level."""
    _check(name, label)


@pytest.mark.slow
@pytest.mark.parametrize("label", list(RISE_EVENTS))
@pytest.mark.parametrize("name", INVARIANT)
def test_controllers_on_the_kalman_estimate_let_go_of_a_rise_of_the_road(name, label):
    """The same, on the controller node's ``estimator: kalman`` (noise-free sensors, as the
    simulator publishes them)."""
    _check(name, label, "kalman")


def test_the_paper_gain_stays_pinned_by_a_rise():
    """What the reference fixes: the paper's law, and the Bryson LQR on absolute heights,
    push for as long as the new level lasts."""
    mean_u, stroke = rise_response("lqr-paper", "step 5 cm")
    assert mean_u < -0.5 and stroke < -0.01
    assert rise_response("lqr", "step 5 cm", level_corner_hz=0.0)[0] < -0.4
    assert rise_response("lqr", "grade 6 %", level_corner_hz=0.0)[0] < -0.9


def test_a_drive_starting_on_a_hill_starts_at_rest():
    """The level starts at the first state's wheel height: a drive that begins 5 m up gives
    the commands of the same drive at level 0."""
    sc = Scenario(road_class="A", speed_kmh=50, distance_m=30.0, controller="lqr")
    z = road_samples(sc)
    a = run_scenario(sc, z)
    b = run_scenario(sc, z + 5.0)
    np.testing.assert_allclose(b.trajectory.u, a.trajectory.u, rtol=0, atol=1e-9)
    assert np.array_equal(b.trajectory.x[0], equilibrium_state(z[0] + 5.0))


def test_warming_up_the_filter_leaves_its_level_and_estimate_untouched():
    """warm_up compiles on scratch copies: a filter warmed up answers a measurement exactly
    as one that was not (the level reference still starts at the first estimate)."""
    from seat_control.controllers import make_controller
    from seat_control.estimation import design_kalman, seat_kit
    from seat_control.kalman import SteadyStateKalman
    from seat_sim.params import BusSeatParams
    law = make_controller("lqr")
    kd = design_kalman(BusSeatParams(), seat_kit(False), speed_kmh=80.0, dt_s=1e-3)
    warm, cold = SteadyStateKalman(kd, law), SteadyStateKalman(kd, law)
    warm.warm_up()
    np.testing.assert_array_equal(warm.level_s, cold.level_s)
    y = np.array([0.3, 0.004, -0.2])
    assert [warm.step(y) for _ in range(5)] == [cold.step(y) for _ in range(5)]

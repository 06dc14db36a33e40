"""What missed deadlines cost, offline: the closed loop in which step k applies the answer to
state k - age[k] (seat_control.closed_loop.simulate_with_ages), with ages injected on purpose.

This is the bound the real-graph tests rely on (tests/test_graph_ros.py): while the plant
never has to go passive, a held command is at most command_timeout_s (10 ms) old, a third of
the actuator lag Ta = 30 ms, so even many held steps barely change the comfort; passive
episodes (u = 0 for longer than the timeout) do.
"""
from __future__ import annotations

import numpy as np
import pytest

from seat_control.closed_loop import simulate, simulate_with_ages
from seat_control.comfort import evaluate
from seat_sim.model import equilibrium_state
from seat_study.engine import Scenario, _model, controller_for, road_samples

SCENARIOS = [("A", 120), ("B", 100), ("C", 60), ("D", 40)]


def _setup(road: str, speed: float, seed: int = 0):
    sc = Scenario(road_class=road, speed_kmh=speed, seed=seed, distance_m=None, duration_s=20.0)
    z = road_samples(sc)
    return _model(sc.plant, 1e-3), controller_for(sc), z, equilibrium_state(z[0])


def _runs(n: int, fraction: float, length: int, rng, timeout: int = 10) -> np.ndarray:
    """Ages with runs of ``length`` non-fresh steps covering ``fraction`` of the drive, as
    the plant applies them: ages 1, 2, ... while below ``timeout``, then -1 (u = 0)."""
    age = np.zeros(n, np.int64)
    for s in rng.choice(n - length - 1, int(fraction * n / length), replace=False):
        run = np.arange(1, length + 1)
        age[s:s + length] = np.where(run < timeout, run, -1)
    return age


def test_fresh_ages_are_the_ideal_loop_bit_for_bit():
    m, law, z, x0 = _setup("B", 100)
    ideal = simulate(m, law, z, x0)
    tr = simulate_with_ages(m, law, z, np.zeros(len(z), np.int64), x0)
    assert np.array_equal(tr.x, ideal.x) and np.array_equal(tr.u, ideal.u)


def test_an_age_applies_the_answer_to_that_older_state():
    m, law, z, x0 = _setup("C", 60)
    age = np.zeros(len(z), np.int64)
    age[5000], age[5001], age[5002] = 1, 2, -1
    tr = simulate_with_ages(m, law, z, age, x0)
    law.reset()                      # the law's answer to each state, in order (it has memory:
    fresh = [law.command(x) for x in tr.x]       # the road level it tracks)
    assert tr.u[5000] == fresh[4999]
    assert tr.u[5001] == fresh[4999]
    assert tr.u[5002] == 0.0
    assert tr.u[5003] == fresh[5003]
    assert tr.u[4999] == fresh[4999] and tr.u[5000] != fresh[5000]


def test_wrong_length_of_ages_is_refused():
    m, law, z, x0 = _setup("A", 120)
    with pytest.raises(ValueError, match=r"age_steps must have shape \(20000,\)"):
        simulate_with_ages(m, law, z, np.zeros(10, np.int64), x0)


@pytest.mark.parametrize("road,speed", SCENARIOS)
def test_held_commands_younger_than_the_timeout_cost_under_1_percent(road, speed):
    m, law, z, x0 = _setup(road, speed)
    aw0 = evaluate(simulate(m, law, z, x0).accel, 1000.0).aw_rms
    rng = np.random.default_rng(7)
    for fraction, length in ((0.05, 1), (0.3, 1), (0.1, 5), (0.3, 9)):
        age = _runs(len(z), fraction, length, rng)
        assert np.all(age >= 0)                              # never passive
        aw = evaluate(simulate_with_ages(m, law, z, age, x0).accel, 1000.0).aw_rms
        assert abs(aw / aw0 - 1) < 0.01, (fraction, length, aw / aw0 - 1)


@pytest.mark.parametrize("road,speed", SCENARIOS)
def test_passive_episodes_cost_more_than_3_percent(road, speed):
    """The bound is not vacuous: runs longer than the timeout (u = 0 for 20 of every 30
    steps in 30 % of the drive) push a_w past the 3 % the graph tests allow."""
    m, law, z, x0 = _setup(road, speed)
    aw0 = evaluate(simulate(m, law, z, x0).accel, 1000.0).aw_rms
    age = _runs(len(z), 0.3, 30, np.random.default_rng(7))
    assert np.any(age < 0)
    aw = evaluate(simulate_with_ages(m, law, z, age, x0).accel, 1000.0).aw_rms
    assert aw / aw0 - 1 > 0.03

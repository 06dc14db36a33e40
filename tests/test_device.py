"""The device rules (seat_sim.device), which the simulator node, the hardware emulator and
the driver all run: command acceptance, the applied command and its reason, the fail-passive
timeout, the sensors, and the step against an independent integrator (scipy's lsim)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lsim

from seat_common.interfaces import (APPLIED_CONFLICT, APPLIED_FRESH, APPLIED_HELD,
                                    APPLIED_INACTIVE, APPLIED_PASSIVE, APPLIED_REFUSED)
from seat_sim.device import CommandRules, SeatDevice, sample_of_stamp
from seat_sim.model import FA, Z1, Z1D, Z2, Z3, continuous_model
from seat_sim.params import GRAVITY_M_S2, TABLE1


def test_fresh_held_then_passive_after_exactly_the_timeout():
    r = CommandRules(timeout_steps=10)
    assert r.offer(0, 0.4, k=0)
    assert r.select(0) == (0.4, APPLIED_FRESH, 0)
    # no newer command: held while the newest answers a sample < 10 steps old ...
    for k in range(1, 10):
        assert r.select(k) == (0.4, APPLIED_HELD, k)
    assert not r.fail_passive
    # ... and u = 0 from age 10 on: one event, counted once
    for k in range(10, 15):
        assert r.select(k) == (0.0, APPLIED_PASSIVE, k)
        assert r.timed_out
    assert r.counters["fail_passive_events"] == 1 and r.counters["fail_passive_steps"] == 5
    assert r.counters["missed_steps"] == 14
    # a fresh command ends the event
    assert r.offer(15, -0.2, k=15)
    assert r.select(15) == (-0.2, APPLIED_FRESH, 0)
    assert not r.fail_passive and not r.timed_out


def test_before_any_command_u_is_zero_and_the_timeout_counts_from_the_start():
    r = CommandRules(timeout_steps=3)
    assert r.select(0) == (0.0, APPLIED_PASSIVE, -1)
    assert r.select(1) == (0.0, APPLIED_PASSIVE, -1) and not r.fail_passive
    r.select(2)                           # k + 1 = 3 steps without a command: the timeout
    assert r.fail_passive and r.counters["fail_passive_events"] == 1


def test_a_command_too_old_to_apply_does_not_end_the_timeout():
    r = CommandRules(timeout_steps=5)
    r.offer(0, 0.3, k=0)
    for k in range(8):
        r.select(k)
    assert r.timed_out
    assert r.offer(1, 0.9, k=8)           # accepted (newer than the one held) ...
    assert r.select(8) == (0.0, APPLIED_PASSIVE, 7)   # ... but 7 steps old: still passive
    assert r.counters["fail_passive_events"] == 1


@pytest.mark.parametrize("j,u,reason", [
    (6, 0.1, "cmd_foreign"),              # answers a sample not yet published
    (-1, 0.1, "cmd_foreign"),             # off the sample grid (sample_of_stamp gives -1)
    (2, 0.1, "cmd_late"),                 # older than the one held
    (3, 0.1, "cmd_late"),                 # a duplicate
    (4, math.nan, "cmd_nan"),
    (4, math.inf, "cmd_nan"),
])
def test_refused_commands_are_counted_by_reason_and_leave_the_held_one(j, u, reason):
    r = CommandRules(timeout_steps=100)
    assert r.offer(3, 0.5, k=3)
    assert not r.offer(j, u, k=5)
    assert r.counters[reason] == 1 and r.j == 3 and r.u == 0.5
    u_applied, why, age = r.select(5)
    assert u_applied == 0.5 and age == 2
    # a refused command is reported on the next held step (not a late one: never refused)
    assert why == (APPLIED_HELD if reason == "cmd_late" else APPLIED_REFUSED)
    assert r.select(6)[1] == APPLIED_HELD


def test_limits_conflict_and_a_commanded_passive():
    r = CommandRules(timeout_steps=10, u_limit=0.8)
    assert r.offer(0, 1.7, k=0) and r.u == 0.8 and r.saturated
    assert r.counters["cmd_clamped"] == 1
    assert r.select(0, conflict=True) == (0.0, APPLIED_CONFLICT, 0)
    assert r.offer(1, 0.5, k=1, passive=True) and r.commanded_passive
    assert r.select(1) == (0.0, APPLIED_PASSIVE, 0)
    assert not r.fail_passive             # asked for, not a timeout
    assert r.counters["passive_steps"] == 2 and r.counters["conflict_steps"] == 1


def test_inactive_applies_zero_and_a_fresh_command_applies_again_after():
    r = CommandRules(timeout_steps=10)
    assert r.offer(0, 0.6, k=0)
    assert r.select(0, inactive=True) == (0.0, APPLIED_INACTIVE, 0)   # arrived, not applied
    assert r.offer(1, 0.3, k=1)
    assert r.select(1, inactive=True) == (0.0, APPLIED_INACTIVE, 0)
    assert r.counters["inactive_steps"] == 2
    assert r.counters["missed_steps"] == 0 and not r.fail_passive   # no fault counted
    assert r.offer(2, -0.2, k=2)
    assert r.select(2) == (-0.2, APPLIED_FRESH, 0)                    # active again


def test_restart_forgets_the_held_command():
    r = CommandRules(timeout_steps=10)
    r.offer(4, 0.2, k=4)
    r.restart(100)
    assert not r.offer(50, 0.1, k=100) and r.counters["cmd_foreign"] == 1
    assert r.select(100) == (0.0, APPLIED_PASSIVE, -1)


def test_sample_of_stamp():
    assert sample_of_stamp(1_000_000_000 + 7_000_000, 1_000_000_000, 1_000_000) == 7
    assert sample_of_stamp(1_000_000_000 + 7_000_001, 1_000_000_000, 1_000_000) == -1
    assert sample_of_stamp(999_000_000, 1_000_000_000, 1_000_000) == -1


def test_bad_rule_parameters_are_refused():
    with pytest.raises(ValueError, match="timeout_steps"):
        CommandRules(0)
    with pytest.raises(ValueError, match="u_limit"):
        CommandRules(5, u_limit=1.5)


def test_the_step_matches_scipys_zoh_simulation_of_the_continuous_model():
    """An independent integrator: scipy.signal.lsim of eqs. (5)-(10) with the inputs held
    over each step (interp=False), against the device's exact-ZOH step."""
    dt, n = 1e-3, 400
    rng = np.random.default_rng(3)
    zeta = np.cumsum(rng.normal(0.0, 2e-4, n + 1))
    u = np.clip(rng.normal(0.0, 0.5, n), -1, 1)
    dev = SeatDevice(TABLE1, dt, timeout_steps=10**6)
    dev.start(zeta[0])
    xs = [dev.x.copy()]
    for k in range(n):
        assert dev.rules.offer(k, u[k], k)
        assert dev.step(k, zeta[k])[1] == APPLIED_FRESH
        xs.append(dev.x.copy())
    ss = continuous_model(TABLE1)
    B = np.hstack([ss.B, ss.H])
    t = np.arange(n + 1) * dt
    inputs = np.column_stack([np.append(u, u[-1]), zeta])
    _, _, x_ref = lsim((ss.A, B, np.eye(7), np.zeros((7, 2))), inputs, t, X0=xs[0],
                       interp=False)
    scale = np.abs(x_ref).max(axis=0) + 1e-12
    assert np.max(np.abs(np.array(xs) - x_ref) / scale) < 1e-6
    assert dev.counters["steps"] == n


def test_sensors_read_gravity_bias_stroke_tyre_and_loss_of_contact():
    dev = SeatDevice(TABLE1, 1e-3, 10, accel_bias=0.05)
    dev.start(0.0)
    seat, floor, stroke, tyre = dev.sample(0.0)
    assert seat == pytest.approx(GRAVITY_M_S2 + 0.05, abs=1e-12)   # at rest: g + bias
    assert floor == pytest.approx(GRAVITY_M_S2, abs=1e-12)
    assert stroke == 0.0 and tyre == 0.0
    ss = continuous_model(TABLE1)
    x = np.zeros(7)
    x[Z1], x[Z2], x[Z1D], x[FA] = 0.012, 0.002, 0.1, 150.0
    dev.x = x
    seat, floor, stroke, _ = dev.sample(0.0)
    assert seat == pytest.approx((ss.A @ x)[Z1D] + GRAVITY_M_S2 + 0.05, rel=1e-12)
    assert stroke == pytest.approx(0.010, abs=1e-15)
    # the wheel lifted by more than its static deflection: off the road, counted once
    x = np.zeros(7)
    x[Z3] = TABLE1.static_tyre_force_n / TABLE1.k3 * 1.01
    dev.x = x
    _, _, _, tyre = dev.sample(0.0)
    assert TABLE1.static_tyre_force_n + tyre < 0
    assert dev.counters["lost_contact_steps"] == 1


def test_the_noise_is_seeded_and_has_its_standard_deviation():
    a = SeatDevice(TABLE1, 1e-3, 10, accel_noise_std=0.3, noise_seed=7)
    b = SeatDevice(TABLE1, 1e-3, 10, accel_noise_std=0.3, noise_seed=7)
    for d in (a, b):
        d.start(0.0)
    sa = np.array([a.sample(0.0)[:2] for _ in range(5000)])
    sb = np.array([b.sample(0.0)[:2] for _ in range(5000)])
    np.testing.assert_array_equal(sa, sb)
    assert np.std(sa[:, 0]) == pytest.approx(0.3, rel=0.05)
    assert abs(np.corrcoef(sa[:, 0], sa[:, 1])[0, 1]) < 0.05      # independent draws

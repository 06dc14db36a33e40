"""Closed-loop simulation of the plant under a saturated state feedback (offline engine).

Timing matches the simulator node: at step k the state x[k] is measured, the command
u[k] = sat(-K x_rel[k]) is computed (x_rel: relative to the tracked road level, see
:mod:`seat_control.level`; the absolute x for ``lqr-paper``) and held over [t_k, t_k+1), and
``x[k+1] = Ad x[k] + Bd u[k] + Hd zeta[k]``. Exact (no linearisation of the saturation).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from seat_sim.discrete import DiscreteModel
from seat_sim.kernels import plant_step, seat_acceleration

from .feedback import StateFeedback, level_feedback, stroke_guard
from .level import level_state

__all__ = ["Trajectory", "simulate", "simulate_stepwise", "simulate_with_ages",
           "simulate_reference_python", "trajectory_buffers"]


class Trajectory(NamedTuple):
    """Sampled closed-loop response. n samples at ``dt_s``.

    x : (n, 7) states [SI]; u : (n,) command [-]; accel : (n,) seat acceleration z1ddot
    [m/s^2]; zeta : (n,) road [m]; dt_s : step [s].
    """

    x: np.ndarray
    u: np.ndarray
    accel: np.ndarray
    zeta: np.ndarray
    dt_s: float


@njit(cache=True)
def _run(Ad, Bd, Hd, Ca, K, Af, Bf, s, stroke_limit_m, stroke_taper, zeta, x0, X, U, ACC):
    n = zeta.shape[0]
    x = x0.copy()
    nxt = np.empty_like(x)
    xc = np.empty_like(x)
    for k in range(n):
        X[k, :] = x
        ACC[k] = seat_acceleration(Ca, x)
        u = level_feedback(K, Af, Bf, s, x, xc, stroke_limit_m, stroke_taper)
        U[k] = u
        plant_step(Ad, Bd, Hd, x, u, zeta[k], nxt)
        x, nxt = nxt, x


def trajectory_buffers(zeta_m, x0=None):
    """``(zeta (n,), X (n, 7), U (n,), ACC (n,), x0 (7,))`` for a closed loop over road
    samples ``zeta_m`` [m]: the road as contiguous float64, empty outputs, the initial state
    (default zeros) [SI]."""
    zeta = np.ascontiguousarray(zeta_m, dtype=float)
    n = zeta.shape[0]
    x0 = np.zeros(7) if x0 is None else np.ascontiguousarray(x0, dtype=float)
    return zeta, np.empty((n, 7)), np.empty(n), np.empty(n), x0


def simulate(model: DiscreteModel, law, zeta_m: np.ndarray,
             x0: np.ndarray | None = None) -> Trajectory:
    """Simulate ``law`` on ``model`` driven by road samples ``zeta_m`` (n,) [m] at model.dt_s.

    A :class:`StateFeedback` runs in the compiled loop; a law with its own compiled loop of
    the same steps (``law.compiled_loop(model, zeta_m, x0)``: the PID, equal to the stepwise
    loop to the bit, tests/test_pid.py) in that; any other law (an object with
    ``command(x) -> u`` and ``reset()``: the MPC) in :func:`simulate_stepwise`."""
    if not isinstance(law, StateFeedback):
        compiled = getattr(law, "compiled_loop", None)
        if compiled is not None:
            return compiled(model, zeta_m, x0)
        return simulate_stepwise(model, law, zeta_m, x0)
    zeta, X, U, ACC, x0 = trajectory_buffers(zeta_m, x0)
    _run(model.Ad, model.Bd, model.Hd, model.Ca, np.ascontiguousarray(law.K, dtype=float),
         law.level_Af, law.level_Bf, level_state(law.level),
         float(law.stroke_limit_m), float(law.stroke_taper), zeta, x0, X, U, ACC)
    return Trajectory(X, U, ACC, zeta, model.dt_s)


def simulate_stepwise(model: DiscreteModel, law, zeta_m: np.ndarray,
                      x0: np.ndarray | None = None) -> Trajectory:
    """The loop of :func:`simulate` for a law that is not a plain state feedback: at step k,
    ``u[k] = law.command(x[k])`` (Python), then the same compiled plant step. ``law.reset()``
    is called first, so each drive starts from the law's initial internal state."""
    zeta, X, U, ACC, x = trajectory_buffers(zeta_m, x0)
    x = x.copy()
    n = zeta.shape[0]
    nxt = np.empty(7)
    law.reset()
    command = law.command
    Ad, Bd, Hd, Ca = model.Ad, model.Bd, model.Hd, model.Ca
    for k in range(n):
        X[k] = x
        ACC[k] = seat_acceleration(Ca, x)
        u = command(x)
        U[k] = u
        plant_step(Ad, Bd, Hd, x, u, zeta[k], nxt)
        x, nxt = nxt, x
    return Trajectory(X, U, ACC, zeta, model.dt_s)


@njit(cache=True)
def _run_ages(Ad, Bd, Hd, Ca, K, Af, Bf, s, stroke_limit_m, stroke_taper, zeta, x0, age, X,
              U, ACC):
    n = zeta.shape[0]
    X[0, :] = x0
    xc = np.empty_like(x0)
    fresh = np.empty(n)          # the law's answer to each state, in order
    for k in range(n):
        x = X[k]
        ACC[k] = seat_acceleration(Ca, x)
        fresh[k] = level_feedback(K, Af, Bf, s, x, xc, stroke_limit_m, stroke_taper)
        a = age[k]
        if a < 0 or a > k:
            u = 0.0
        else:
            u = fresh[k - a]
        U[k] = u
        if k + 1 < n:
            plant_step(Ad, Bd, Hd, x, u, zeta[k], X[k + 1])


def simulate_with_ages(model: DiscreteModel, law: StateFeedback, zeta_m: np.ndarray,
                       age_steps: np.ndarray, x0: np.ndarray | None = None) -> Trajectory:
    """Closed loop in which step k applies the command computed from state ``k - age[k]``.

    ``age_steps`` (n,) int: 0 = a fresh command (the ideal loop, :func:`simulate`); a > 0 =
    the plant held the answer to a state ``a`` steps old (missed deadlines); -1 = u = 0
    (fail-passive, or no command yet). This is what the simulator node does with the
    commands that reach it, so replaying the ages of its ``/seat/applied`` record reproduces
    a real-time drive, and random ages show what missed deadlines cost. With the level
    reference on, the law is the controller's that saw every state (as it does when it keeps
    up: the states it does not answer step its level filter too).
    """
    zeta = np.ascontiguousarray(zeta_m, dtype=float)
    n = zeta.shape[0]
    age = np.ascontiguousarray(age_steps, dtype=np.int64)
    if age.shape != (n,):
        raise ValueError(f"age_steps must have shape ({n},) like the road, got {age.shape}")
    X = np.empty((n, 7))
    U = np.empty(n)
    ACC = np.empty(n)
    x0 = np.zeros(7) if x0 is None else np.ascontiguousarray(x0, dtype=float)
    _run_ages(model.Ad, model.Bd, model.Hd, model.Ca, np.ascontiguousarray(law.K, dtype=float),
              law.level_Af, law.level_Bf, level_state(law.level),
              float(law.stroke_limit_m), float(law.stroke_taper), zeta, x0, age, X, U, ACC)
    return Trajectory(X, U, ACC, zeta, model.dt_s)


def simulate_reference_python(model: DiscreteModel, law: StateFeedback, zeta_m: np.ndarray):
    """Plain-Python, one-sample-at-a-time reference of :func:`simulate` (for benchmarks/tests)
    for a law on the absolute state (level reference off).

    Returns the same :class:`Trajectory`; it uses numpy matrix products, not the kernels
    (the stroke guard, an elementwise rule, is shared).
    """
    if law.level.active:
        raise ValueError("simulate_reference_python: only a law on the absolute state "
                         "(level reference off)")
    n = len(zeta_m)
    X = np.empty((n, 7))
    U = np.empty(n)
    ACC = np.empty(n)
    x = np.zeros(7)
    K = np.asarray(law.K, dtype=float)
    for k in range(n):
        X[k] = x
        ACC[k] = model.Ca @ x
        u = min(1.0, max(-1.0, -float(K @ x)))
        u = stroke_guard(u, x[0] - x[2], law.stroke_limit_m, law.stroke_taper)
        U[k] = u
        x = model.Ad @ x + model.Bd * u + model.Hd * zeta_m[k]
    return Trajectory(X, U, ACC, np.asarray(zeta_m, dtype=float), model.dt_s)

"""The saturated state feedback of the stack (no rclpy): ``u = guard(sat(-K x))``, on the
absolute state or on the state relative to the tracked road level (:mod:`.level`).

The compiled :func:`feedback_command` is the one implementation of the state feedback, and
:func:`level_feedback` of it on the level-relative state: the offline engine, the Kalman path
and the controller node all call them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from seat_sim.params import TABLE1, BusSeatParams

from .errors import DesignError
from .level import OFF, LevelReference, level_relative, level_state

__all__ = ["saturate", "stroke_guard", "feedback_command", "level_feedback", "StateFeedback",
           "closed_loop_poles", "check_stabilising"]


@njit(cache=True)
def saturate(u, limit=1.0):
    """Clamp ``u`` to [-limit, limit]; NaN maps to 0 (fail-passive)."""
    if not (u == u):  # NaN
        return 0.0
    if u > limit:
        return limit
    if u < -limit:
        return -limit
    return u


@njit(cache=True)
def stroke_guard(u, stroke_m, limit_m, taper_start):
    """Limit ``u`` near the seat's end stops (|z1 - z2| -> ``limit_m``).

    Fa > 0 (u > 0) extends the stroke z1 - z2. Beyond ``taper_start * limit_m`` the command
    that pushes further toward the nearer end stop is scaled down linearly, to zero at the
    stop; the command away from it is untouched. ``limit_m <= 0`` disables the guard.
    """
    if limit_m <= 0.0:
        return u
    s_on = taper_start * limit_m
    span = limit_m - s_on
    if stroke_m > s_on and u > 0.0:
        cap = (limit_m - stroke_m) / span if span > 0.0 else 0.0
        cap = 0.0 if cap < 0.0 else cap
        return u if u < cap else cap
    if stroke_m < -s_on and u < 0.0:
        cap = (limit_m + stroke_m) / span if span > 0.0 else 0.0
        cap = 0.0 if cap < 0.0 else cap
        return u if u > -cap else -cap
    return u


@njit(cache=True)
def feedback_command(K, x, stroke_limit_m=0.05, stroke_taper=0.8):
    """Normalised command ``u = guard(sat(-K . x))`` in [-1, 1]. K, x : (7,).

    The stroke guard (:func:`stroke_guard`) keeps the actuator from driving the seat into
    its end stops at ``stroke_limit_m`` [m] (default 0.05 m, the paper's y_max; 0 = off).
    """
    acc = 0.0
    for j in range(x.shape[0]):
        acc -= K[j] * x[j]
    return stroke_guard(saturate(acc, 1.0), x[0] - x[2], stroke_limit_m, stroke_taper)


@njit(cache=True)
def level_feedback(K, Af, Bf, s, x, xc, stroke_limit_m=0.05, stroke_taper=0.8):
    """:func:`feedback_command` on ``x`` relative to the tracked road level: ``xc`` (n,)
    receives it and the level filter ``(Af, Bf, s)`` steps
    (:func:`seat_control.level.level_relative`). K, x, xc : (n,)."""
    level_relative(Af, Bf, s, x, xc)
    return feedback_command(K, xc, stroke_limit_m, stroke_taper)


@dataclass(frozen=True)
class StateFeedback:
    """A named saturated state-feedback law. K : (7,) gain [per state unit].

    ``level``: the road-level reference (:mod:`seat_control.level`; off = the absolute
    state). ``K_estimate``: (9,) the law's own gain on the Kalman estimate where it differs
    from K padded with zeros (``lqg``: its term on the estimated road). :meth:`command` is
    stateful when the level reference is on: call :meth:`reset` before a new drive.
    """

    name: str
    K: np.ndarray
    stroke_limit_m: float = 0.05
    stroke_taper: float = 0.8
    level: LevelReference = OFF
    K_estimate: np.ndarray | None = None

    def __post_init__(self) -> None:
        Af, Bf = self.level.matrices()
        object.__setattr__(self, "level_Af", Af)
        object.__setattr__(self, "level_Bf", Bf)
        object.__setattr__(self, "level_s", level_state(self.level))
        object.__setattr__(self, "_xc", np.zeros(7))

    @property
    def active(self) -> bool:
        """False for the passive seat (K = 0)."""
        return bool(np.any(self.K != 0.0))

    def reset(self) -> None:
        """Restart the level reference (a new drive)."""
        self.level_s[:] = level_state(self.level)

    def observe(self, x: np.ndarray) -> None:
        """A state not answered (the loop fell behind): step the level reference on it."""
        level_relative(self.level_Af, self.level_Bf, self.level_s,
                       np.ascontiguousarray(x, dtype=float), self._xc)

    def command(self, x: np.ndarray) -> float:
        """Normalised command for state x (7,) [SI]; steps the level reference."""
        return float(level_feedback(self.K, self.level_Af, self.level_Bf, self.level_s,
                                    np.ascontiguousarray(x, dtype=float), self._xc,
                                    self.stroke_limit_m, self.stroke_taper))


def closed_loop_poles(K: np.ndarray, params: BusSeatParams = TABLE1) -> np.ndarray:
    """Poles [1/s] of the unsaturated loop u = -K x on the continuous model (eqs. 5-10)."""
    from seat_sim.model import continuous_model
    m = continuous_model(params)
    return np.linalg.eigvals(m.A - m.B @ np.asarray(K, dtype=float).reshape(1, -1))


def check_stabilising(K: np.ndarray, params: BusSeatParams = TABLE1) -> None:
    """Raise :class:`DesignError` if ``u = -K x`` leaves a closed-loop pole with a real part
    >= 0 (an explicit gain that would drive the seat into its end stops)."""
    worst = float(np.max(closed_loop_poles(K, params).real))
    if not worst < 0.0:
        raise DesignError(f"gain K does not stabilise the seat: a closed-loop pole has real "
                          f"part {worst:+.3g} 1/s (must be < 0)")

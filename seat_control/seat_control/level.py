"""The road-level reference: what makes every controller blind to a constant road level and
to a constant grade (no rclpy).

A bus climbing a 6 % grade at 36 km/h rises at 0.6 m/s; after a 5 cm bridge deck it sits
5 cm higher for good. The paper's law (eq. 22) feeds back the absolute heights and
velocities, so it pushes against both for as long as they last. Every controller here
(``lqr``, ``mpc``, ``pid``, ``skyhook``, ``lqg``; not ``lqr-paper``) instead acts on the
state **relative to a tracked road level**: a second-order tracking filter follows the
wheel height ``l = z3`` with

    L' = V + 2 d w (l - L),   V' = w^2 (l - L),       w = 2 pi corner_hz

(``L`` [m] the level, ``V`` [m/s] its rate; d the damping, 1/sqrt(2)). From ``l`` to ``L``
the transfer is ``(2 d w s + w^2) / (s^2 + 2 d w s + w^2)``: type 2, so a step *and* a ramp of
the road are followed with no error in steady state, and the law sees

    x_rel = x - L [1, 0, 1, 0, 1, 0, 0] - V [0, 1, 0, 1, 0, 1, 0]

(and ``zeta - L`` for the estimator's road state). The plant is invariant to a common
translation of the three masses and the road (eqs. 1-4), so on a constant level or grade the
steady state of the seat gives ``x_rel = 0`` and ``u = 0``. Above the corner the filter lets
the heights through unchanged, so the law is the designed one in the band that matters for
ISO 2631 (0.5-80 Hz). The cost and the choice of the corner: docs/controllers.md, "Road
level".

The filter is discretised exactly (zero-order hold, ``scipy.signal.cont2discrete``) at the
loop's step; one compiled kernel, :func:`level_relative`, steps it in every loop of the stack
(offline engine, controller node, Kalman path). Its state is ``s = [L, V, mode]``: mode 0 =
not started (the first state sets ``L = z3``, ``V = z3dot``), 1 = running, -1 = off (the
state passes through unchanged: the absolute law).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import DesignError

__all__ = ["LevelReference", "DEFAULT_LEVEL_CORNER_HZ", "LEVEL_DAMPING", "OFF",
           "level_relative", "level_state", "MAX_LEVEL_CORNER_HZ"]

#: Corner of the level reference [Hz]: a_w +0.9 % over the absolute law on the paper's 14
#: scenarios, and the command back within 0.03 of 0 from 4 s after a 10 cm step
#: (docs/controllers.md, "Road level").
DEFAULT_LEVEL_CORNER_HZ = 0.15
#: Damping of the tracking filter [-].
LEVEL_DAMPING = 1.0 / math.sqrt(2.0)
#: Highest accepted corner [Hz]: above it the filter reaches into the seat mode (1.28 Hz).
MAX_LEVEL_CORNER_HZ = 1.0


@dataclass(frozen=True)
class LevelReference:
    """The level reference's design: ``corner_hz`` [Hz] (0 = off: absolute heights, the
    paper's law), ``dt_s`` [s] the loop step, ``damping`` [-]."""

    corner_hz: float = DEFAULT_LEVEL_CORNER_HZ
    dt_s: float = 1e-3
    damping: float = LEVEL_DAMPING

    def __post_init__(self) -> None:
        c = self.corner_hz
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) \
                or c < 0 or c > MAX_LEVEL_CORNER_HZ:
            raise DesignError(f"level_corner_hz must be a number in [0, "
                              f"{MAX_LEVEL_CORNER_HZ:g}] Hz (0 = off; -1 = the controller's "
                              f"own), got {c!r}")
        if not (isinstance(self.dt_s, (int, float)) and math.isfinite(self.dt_s)
                and self.dt_s > 0):
            raise DesignError(f"level reference dt_s must be a number > 0 s, got "
                              f"{self.dt_s!r}")
        if not (math.isfinite(self.damping) and self.damping > 0):
            raise DesignError(f"level reference damping must be > 0, got {self.damping!r}")
        object.__setattr__(self, "corner_hz", float(c))

    @property
    def active(self) -> bool:
        """False when off (corner 0)."""
        return self.corner_hz > 0.0

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Af (2, 2), Bf (2,))``: ``[L, V][k+1] = Af [L, V][k] + Bf l[k]`` (exact ZOH);
        zeros when off."""
        if not self.active:
            return np.zeros((2, 2)), np.zeros(2)
        from scipy.signal import cont2discrete
        w, d = 2.0 * math.pi * self.corner_hz, self.damping
        A = np.array([[-2.0 * d * w, 1.0], [-w * w, 0.0]])
        B = np.array([[2.0 * d * w], [w * w]])
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), self.dt_s, "zoh")
        return np.ascontiguousarray(Ad), np.ascontiguousarray(Bd.reshape(-1))


#: A reference that is off.
OFF = LevelReference(0.0)


def level_state(ref: LevelReference) -> np.ndarray:
    """A fresh filter state (3,) for ``ref``: not started, or off."""
    return np.array([0.0, 0.0, 0.0 if ref.active else -1.0])


@njit(cache=True)
def level_relative(Af, Bf, s, x, out):
    """Write ``x`` relative to the tracked level into ``out`` and step the filter.

    Af : (2, 2), Bf : (2,) from :meth:`LevelReference.matrices`; s : (3,) state
    ``[L m, V m/s, mode]``, updated in place; x : (n,) the plant state (n = 7) or an
    estimate whose entry 7 is the road ``zeta`` (n > 7) [SI]; out : (n,) (may not alias x).

    Positions z1, z2, z3 (and zeta) get ``- L``, velocities ``- V``; the rest is copied.
    Mode -1 (off) or a non-finite ``x`` copy ``x`` unchanged and leave ``s`` as it was (a bad
    sample does not reach the level). Mode 0 starts the filter at this state's wheel height
    and rate. The command for this state uses the level *before* this state's update, so
    the output of step k depends on the states up to k - 1 and on x[k] itself only through
    the law.
    """
    n = x.shape[0]
    finite = True
    for j in range(n):
        out[j] = x[j]
        if not (x[j] - x[j] == 0.0):
            finite = False
    if s[2] < 0.0 or not finite:
        return
    if s[2] == 0.0:
        s[0] = x[4]
        s[1] = x[5]
        s[2] = 1.0
    lv, vv = s[0], s[1]
    out[0] -= lv
    out[2] -= lv
    out[4] -= lv
    out[1] -= vv
    out[3] -= vv
    out[5] -= vv
    if n > 7:
        out[7] -= lv
    src = x[4]
    s[0] = Af[0, 0] * lv + Af[0, 1] * vv + Bf[0] * src
    s[1] = Af[1, 0] * lv + Af[1, 1] * vv + Bf[1] * src

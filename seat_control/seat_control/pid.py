"""Discrete PID seat controller (``--controller pid``), a baseline for the LQR.

What it acts on
---------------
The PID regulates the seat's **absolute (inertial) vertical velocity** z1dot to 0 (keep the
seat still in inertial space). Its three terms are then the three classic "sky-hook" elements
between the seat mass and an inertial reference:

* P on velocity is the sky-hook damper ``F = -c_sky z1dot`` (Karnopp, Crosby & Harwood,
  "Vibration control using semi-active force generators", ASME J. Eng. Ind. 96(2), 1974:
  absolute-velocity feedback). With I and D off the law *is* the ``skyhook`` controller of
  :mod:`.controllers` with ``c_sky = Kp``;
* I of velocity is absolute seat displacement: a sky-hook spring (leaky, see below);
* D of velocity is absolute seat acceleration: a virtual added mass.

Why velocity and not acceleration: PID seat controllers in the literature act on either
signal (some take the seat acceleration, some its displacement as the error), and we could
not confirm from a source we can quote which one is "the" standard. The choice here follows
sky-hook's velocity feedback, the standard reference law of seat and vehicle suspension
control, so that the PID contains sky-hook as its P part and the optimiser can only add to it.
Alfadhli, Darling & Hillis (Appl. Sci. 8(4), 603, 2018) is an example of the practice this
module follows: a PID active seat as the baseline, gains optimised on a comfort measure with
the actuator force and the seat stroke as constraints.

Signals (only what a real seat can measure)
-------------------------------------------
The law takes the plant state x (7,) in the layout of :data:`seat_sim.model.STATE_NAMES`, as
every controller of the stack does, and uses from it only:

* the seat velocity ``x[1]`` (z1dot). On hardware: the integrated seat accelerometer,
  high-passed; the leaky integrator below then stands for that high-pass as well;
* the stroke ``x[0] - x[2]`` (z1 - z2, a stroke sensor), for the stroke guard only.

No model enters the law but the actuator gain ``ka`` (force to command). In particular the D
term differentiates the velocity it is given rather than computing the acceleration from the
state with the design model (``Ca @ x``): that would be an exact accelerometer only while the
plant equals the design, and a wrong one in the seat-wear sweeps (a worn seat, k1 and c1
halved, then destabilises the tuned loop; differentiating the measured velocity it does not).
On hardware the velocity's derivative is the accelerometer signal itself, filtered the same.

Discrete law at ``dt_s`` (default 1 ms), step k, reference 0, error ``e = -z1dot``::

    D[k]   = alpha D[k-1] + (1 - alpha)(e[k] - e[k-1])/dt  alpha = exp(-dt / Tf)  [m/s^2]
    F[k]   = Kp e[k] + Ki I[k] + Kd D[k]                                          [N]
    u[k]   = stroke_guard(saturate(F[k] / ka), z1 - z2, stroke_limit_m, stroke_taper)
    I[k+1] = lam I[k] + dt e[k]   (I[0] = 0)                 lam = exp(-dt / leak_s) [m]

* **Integrator** (forward Euler, as in Astrom & Wittenmark's discrete PID, so a constant
  error gives the ramp ``I[k] = k dt e`` when the leak is off). It is *leaky*: the integral of the absolute velocity is the absolute
  seat displacement, which a pure integrator would hold against the road's long waves (a bus
  climbing a hill must lift the seat with it) and which drifts when the velocity comes from an
  integrated accelerometer. With the leak the integrator is ``1/(s + 1/leak_s)``: an
  integrator above ``1/(2 pi leak_s)`` Hz and a finite gain ``leak_s`` below it (a first-order
  high-pass on the displacement). ``leak_s = inf`` makes it a pure integrator.
* **Anti-windup by clamping** (conditional integration): when the applied command differs from
  ``F/ka`` (saturated at +-1, or cut by the stroke guard) and the error would integrate
  ``F`` further past that limit, the integrator does not integrate (``I[k+1] = lam I[k]``).
  So it stops within one step of reaching the limit, and the command leaves the limit one
  step after the error reverses.
* **Derivative**: the backward difference of the error through a first-order low-pass with
  time constant ``deriv_filter_s`` (default :data:`DEFAULT_DERIV_FILTER_S` = 5 ms, a 32 Hz
  corner: 14 deg of lag at 8 Hz, the top of the Wk plateau, and a cut of the difference's
  noise above). Its response to an error ramp of unit slope is ``1 - exp(-k dt / Tf)``, the
  first-order step response; ``deriv_filter_s = 0`` leaves the raw difference. On the first
  step of a drive (no previous error) the difference is taken as 0, so the derivative does
  not kick.
* A non-finite state (NaN or inf) gives ``u = 0`` (fail-passive) and leaves the internal
  states untouched, so one bad sample does not poison the integrator or the difference.

Gains are forces per signal, so they read as physical elements: ``Kp`` [N s/m] (a damping
coefficient), ``Ki`` [N/m] (a stiffness), ``Kd`` [N s^2/m = kg] (a mass); ``u = F / ka``.
The defaults were tuned by ``tools/tune_pid.py``: differential evolution on the mean a_w of
the paper's 14 scenarios (100 m drives), with the peak stroke <= 0.05 m, the saturation share
<= 10 % and the loop's peak sensitivity Ms <= 2 as penalties. On this model the tuned law
beats both LQR gains on a_w nearly everywhere; docs/controllers.md (section PID) has the
figures and why that says more about the LQR's weights than about PID against LQR.

:func:`pid_step` (numba) is the one implementation of the law: :meth:`PidLaw.command` (the
controller node, :func:`seat_control.closed_loop.simulate_stepwise`) and the compiled loop
:func:`simulate_pid` (tuning, tests) both call it.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from seat_sim.kernels import plant_step, seat_acceleration
from seat_sim.params import TABLE1, BusSeatParams

from .closed_loop import Trajectory, trajectory_buffers
from .errors import DesignError
from .feedback import saturate, stroke_guard
from .level import OFF, LevelReference, level_relative, level_state

__all__ = [
    "PidGains", "PidLaw", "make_pid", "pid_step", "simulate_pid",
    "DEFAULT_KP_N_S_PER_M", "DEFAULT_KI_N_PER_M", "DEFAULT_KD_KG", "DEFAULT_LEAK_S",
    "DEFAULT_DERIV_FILTER_S", "DEFAULT_GAINS", "DEFAULT_STROKE_LIMIT_M", "DEFAULT_STROKE_TAPER",
]

# Tuned by tools/tune_pid.py (its default run; docs/controllers.md, PID). The optimiser all
# but dropped P: the leaky I term is itself a low-passed sky-hook damper, Ki leak_s = 8.27
# kN s/m below 1/(2 pi leak_s) = 1.36 Hz, a 70.7 kN/m sky-hook spring above it.
#: Tuned proportional gain on seat velocity [N s/m] (a sky-hook damping coefficient).
DEFAULT_KP_N_S_PER_M = 2.78635
#: Tuned integral gain [N/m] (on the leaky integral of velocity: a sky-hook stiffness).
DEFAULT_KI_N_PER_M = 70703.9
#: Tuned derivative gain [N s^2/m = kg] (on the filtered derivative of the seat velocity,
#: i.e. the seat acceleration: an added mass).
DEFAULT_KD_KG = 345.056
#: Leak time constant of the integrator [s] (high-pass corner 1/(2 pi leak_s) Hz).
DEFAULT_LEAK_S = 0.11703
#: Time constant of the D term's first-order filter [s] (32 Hz corner).
DEFAULT_DERIV_FILTER_S = 0.005
#: Seat end stop of the stroke guard [m] (the paper's y_max, as the state feedbacks).
DEFAULT_STROKE_LIMIT_M = 0.05
#: Fraction of the end stop beyond which the stroke guard tapers the command [-].
DEFAULT_STROKE_TAPER = 0.8


class PidGains(NamedTuple):
    """PID gains and time constants, SI.

    kp_n_s_per_m : Kp [N s/m]; ki_n_per_m : Ki [N/m]; kd_kg : Kd [N s^2/m = kg];
    leak_s : integrator leak time constant [s] (> 0; ``inf`` = pure integrator);
    deriv_filter_s : time constant of the D term's first-order filter [s] (>= 0; 0 = none).
    """

    kp_n_s_per_m: float = DEFAULT_KP_N_S_PER_M
    ki_n_per_m: float = DEFAULT_KI_N_PER_M
    kd_kg: float = DEFAULT_KD_KG
    leak_s: float = DEFAULT_LEAK_S
    deriv_filter_s: float = DEFAULT_DERIV_FILTER_S


#: The tuned defaults (see the constants above).
DEFAULT_GAINS = PidGains()

# Internal state vector of the law (float64, length 3).
_I, _D, _E = 0, 1, 2


@njit(cache=True)
def pid_step(state, x, kp, ki, kd, lam, alpha, inv_ka, dt_s, stroke_limit_m, stroke_taper):
    """One step of the PID (module docstring): returns u in [-1, 1] and updates ``state``.

    state : (3,) float64, updated in place: [leaky integral I[k] of the error [m], filtered
    error derivative D[k-1] [m/s^2], previous error e[k-1] [m/s] (NaN = none: a new drive)];
    x : (7,) plant state [SI]; kp [N s/m], ki [N/m], kd [kg]; lam = exp(-dt/leak_s) and
    alpha = exp(-dt/Tf) [-]; inv_ka = 1/ka [1/N]; dt_s [s]; stroke_limit_m [m] (<= 0: guard
    off); stroke_taper [-]. A non-finite x gives 0 and leaves ``state`` unchanged.
    """
    for j in range(x.shape[0]):
        if not math.isfinite(x[j]):
            return 0.0
    e = -x[1]
    e_prev = state[_E]
    de = (e - e_prev) / dt_s if e_prev == e_prev else 0.0   # no kick on a drive's 1st step
    d = alpha * state[_D] + (1.0 - alpha) * de
    i = state[_I]
    v = (kp * e + ki * i + kd * d) * inv_ka
    u = stroke_guard(saturate(v, 1.0), x[0] - x[2], stroke_limit_m, stroke_taper)
    push = ki * e
    if u != v and ((v > u and push > 0.0) or (v < u and push < 0.0)):
        state[_I] = lam * i        # clamping anti-windup: the limit holds, only leak
    else:
        state[_I] = lam * i + dt_s * e
    state[_D] = d
    state[_E] = e
    return u


def _check(name: str, value, *, positive: bool = False, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DesignError(f"pid {name} must be a number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not (allow_inf and v > 0)):
        raise DesignError(f"pid {name} must be finite{' or inf' if allow_inf else ''}, "
                          f"got {value!r}")
    if (v <= 0.0) if positive else (v < 0.0):
        raise DesignError(f"pid {name} must be {'> 0' if positive else '>= 0'}, got {value!r}")
    return v


class PidLaw:
    """Discrete PID on the seat's absolute velocity (module docstring), with internal states.

    Interface of the stack's laws: ``name``, ``active``, ``dt_s`` [s], ``stroke_limit_m``
    [m], ``stroke_taper`` [-], :meth:`reset` and :meth:`command`. Build it with
    :func:`make_pid`.
    """

    name = "pid"
    active = True
    stateful = True      # its states assume every 1 ms step: a skipped state steps it too

    def __init__(self, gains: PidGains, ka_n: float, dt_s: float = 1e-3,
                 stroke_limit_m: float = DEFAULT_STROKE_LIMIT_M,
                 stroke_taper: float = DEFAULT_STROKE_TAPER,
                 level: LevelReference = OFF) -> None:
        g = PidGains(*gains)
        g = PidGains(_check("kp_n_s_per_m", g.kp_n_s_per_m), _check("ki_n_per_m", g.ki_n_per_m),
                     _check("kd_kg", g.kd_kg),
                     _check("leak_s", g.leak_s, positive=True, allow_inf=True),
                     _check("deriv_filter_s", g.deriv_filter_s))
        self.dt_s = _check("dt_s", dt_s, positive=True)
        self.ka_n = _check("ka_n", ka_n, positive=True)
        self.gains = g
        self.stroke_limit_m = float(stroke_limit_m)
        self.stroke_taper = float(stroke_taper)
        self._lam = math.exp(-self.dt_s / g.leak_s)
        self._alpha = math.exp(-self.dt_s / g.deriv_filter_s) if g.deriv_filter_s > 0 else 0.0
        self.state = np.zeros(3)
        self.level = level
        self.level_Af, self.level_Bf = level.matrices()
        self.level_s = level_state(level)
        self._xc = np.zeros(7)
        self.reset()

    def compiled_loop(self, model, zeta_m: np.ndarray,
                      x0: np.ndarray | None = None) -> Trajectory:
        """:func:`simulate_pid` of this law: what :func:`seat_control.closed_loop.simulate`
        runs for a PID (the stepwise loop's steps, compiled)."""
        return simulate_pid(model, self, zeta_m, x0)

    def reset(self) -> None:
        """Zero the integrator and the derivative filter, forget the previous error, restart
        the level reference (a new drive)."""
        self.state[:] = (0.0, 0.0, math.nan)
        self.level_s[:] = level_state(self.level)

    def _args(self):
        g = self.gains
        return (g.kp_n_s_per_m, g.ki_n_per_m, g.kd_kg, self._lam, self._alpha,
                1.0 / self.ka_n, self.dt_s, self.stroke_limit_m, self.stroke_taper)

    def observe(self, x: np.ndarray) -> None:
        """A state not answered (the loop fell behind): one step of the law, its u unused, so
        that its states keep the 1 ms step they assume."""
        self.command(x)

    def command(self, x: np.ndarray) -> float:
        """Normalised command u in [-1, 1] for plant state x (7,) [SI], on x relative to the
        tracked road level (``level``); advances one step."""
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (7,):
            raise ValueError(f"pid: state x must have shape (7,), got {x.shape}")
        level_relative(self.level_Af, self.level_Bf, self.level_s, x, self._xc)
        return float(pid_step(self.state, self._xc, *self._args()))

    def __repr__(self) -> str:
        return (f"PidLaw({self.gains!r}, ka_n={self.ka_n}, dt_s={self.dt_s}, "
                f"stroke_limit_m={self.stroke_limit_m}, stroke_taper={self.stroke_taper})")


def make_pid(params: BusSeatParams = TABLE1, gains: PidGains | None = None,
             dt_s: float = 1e-3, level: LevelReference = OFF) -> PidLaw:
    """The PID for the plant ``params`` (only its actuator gain ka, which turns the force
    into the normalised command), with ``gains`` (default :data:`DEFAULT_GAINS`, the tuned
    ones) at loop step ``dt_s`` [s], on the state relative to the road ``level``."""
    return PidLaw(DEFAULT_GAINS if gains is None else PidGains(*gains), params.ka, dt_s,
                  level=level)


@njit(cache=True)
def _run(Ad, Bd, Hd, Ca, Af, Bf, s, state, kp, ki, kd, lam, alpha, inv_ka, dt_s,
         stroke_limit_m, stroke_taper, zeta, x0, X, U, ACC):
    x = x0.copy()
    nxt = np.empty_like(x)
    xc = np.empty_like(x)
    for k in range(zeta.shape[0]):
        X[k, :] = x
        ACC[k] = seat_acceleration(Ca, x)
        level_relative(Af, Bf, s, x, xc)
        u = pid_step(state, xc, kp, ki, kd, lam, alpha, inv_ka, dt_s, stroke_limit_m,
                     stroke_taper)
        U[k] = u
        plant_step(Ad, Bd, Hd, x, u, zeta[k], nxt)
        x, nxt = nxt, x


def simulate_pid(model, law: PidLaw, zeta_m: np.ndarray,
                 x0: np.ndarray | None = None) -> Trajectory:
    """Compiled closed loop of ``law`` on ``model`` (a :class:`seat_sim.discrete.DiscreteModel`)
    over road samples ``zeta_m`` (n,) [m]: the loop of
    :func:`seat_control.closed_loop.simulate_stepwise` (``law.reset()``, then per step
    ``u[k] = law.command(x[k])`` and the plant step), with the same :func:`pid_step`, in numba.
    ``law.dt_s`` must equal ``model.dt_s``. The law's internal state ends where the stepwise
    loop leaves it."""
    if not math.isclose(law.dt_s, model.dt_s, rel_tol=1e-12):
        raise DesignError(f"pid dt_s {law.dt_s} s differs from the model's step "
                          f"{model.dt_s} s")
    zeta, X, U, ACC, x0 = trajectory_buffers(zeta_m, x0)
    law.reset()
    _run(model.Ad, model.Bd, model.Hd, model.Ca, law.level_Af, law.level_Bf, law.level_s,
         law.state, *law._args(), zeta, x0, X, U, ACC)
    return Trajectory(X, U, ACC, zeta, model.dt_s)

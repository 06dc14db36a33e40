"""Linear MPC of the seat with its two limits as constraints: the stroke end stop
``|z1 - z2| <= stroke_limit_m`` (soft: one slack with a heavy exact penalty) and the
actuator saturation ``|u| <= 1`` (hard).

Design (docs/controllers.md):

* Prediction on a grid of ``step_s`` (default 5 ms) over ``horizon`` steps (default 24:
  120 ms, four actuator lags), with the exact ZOH model of the plant at that step. The road
  is the LQR's unknown disturbance (zero in the prediction), as in eqs. (11)-(21).
* Cost: the paper's Bryson weights (eqs. 15-19), the continuous cost ``integral(x'Qx + u'Ru)
  dt`` integrated exactly over each step with the input held (Van Loan), which gives
  ``Qd, Rd`` and a cross term ``Nd``. Terminal cost: the solution P of the discrete Riccati
  equation for the same weights. So, wherever no limit is active, the first input equals the
  discrete LQR ``u = -K_d x`` of that cost on that grid, to round-off (dynamic programming;
  ``tests/test_mpc.py`` checks it against python-control's ``dlqr``). K_d tends to the
  continuous design's K of :mod:`seat_control.lqr` as the step shrinks; at 5 ms the two
  differ by a few per cent (``MpcDesign.gain_difference``).
* Condensed QP in the ``horizon`` inputs plus the slack, solved by DAQP (a dual active-set
  solver for small dense QPs; its workspace is set up once and only the linear term and the
  bounds change per solve). Why DAQP: ``benchmarks/bench_qp_solvers.py`` and
  docs/performance.md.
* In the 1 kHz loop the problem is re-solved at every step from the measured (or estimated)
  state: receding horizon, the first input applied for one 1 ms step. In real time DAQP stops
  itself at ``time_budget_s`` (checked between its iterations); a solve without an optimum,
  or one that still ended past the budget, gives the LQR command for that step instead,
  counted in ``fallbacks``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from seat_sim.model import Z1, Z2, continuous_model
from seat_sim.params import TABLE1, BusSeatParams

from .errors import DesignError
from .feedback import StateFeedback, feedback_command, saturate
from .level import OFF, LevelReference, level_relative, level_state
from .lqr import PAPER_WEIGHTS, BrysonWeights, design_lqr

__all__ = ["MpcSettings", "MpcDesign", "MpcLaw", "design_mpc", "discretize_cost",
           "DEFAULT_MPC"]


@dataclass(frozen=True)
class MpcSettings:
    """MPC tuning. step_s : prediction step [s]; horizon : steps [-]; stroke_limit_m : end
    stop [m] (the paper's y_max, 0.05 m); stroke_margin_m : the prediction keeps the stroke
    within ``stroke_limit_m - stroke_margin_m`` [m], since it cannot see the road coming (a
    hump lifts the wheel after the prediction was made); stroke_penalty : exact-penalty
    weight of the stroke slack [cost per m], and stroke_penalty_quadratic [cost per m^2];
    time_budget_s : in real time, the longest solve before the LQR command is used instead
    [s]; iter_limit : DAQP iterations [-]."""

    step_s: float = 0.005
    horizon: int = 24
    stroke_limit_m: float = 0.05
    stroke_margin_m: float = 0.005
    stroke_penalty: float = 1.0e4
    stroke_penalty_quadratic: float = 1.0e6
    time_budget_s: float = 4.0e-4
    iter_limit: int = 200

    def __post_init__(self) -> None:
        for name in ("step_s", "stroke_limit_m", "stroke_penalty", "time_budget_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise DesignError(f"mpc {name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.stroke_penalty_quadratic)
                and self.stroke_penalty_quadratic > 0):
            # (0 leaves the slack's Hessian entry below DAQP's singularity tolerance)
            raise DesignError(f"mpc stroke_penalty_quadratic must be > 0, got "
                              f"{self.stroke_penalty_quadratic!r}")
        if not (math.isfinite(self.stroke_margin_m)
                and 0 <= self.stroke_margin_m < self.stroke_limit_m):
            raise DesignError(f"mpc stroke_margin_m must be >= 0 m and below stroke_limit_m "
                              f"({self.stroke_limit_m:g} m), got {self.stroke_margin_m!r}")
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 200):
            raise DesignError(f"mpc horizon must be an integer in 1..200 steps, got "
                              f"{self.horizon!r}")
        if not (isinstance(self.iter_limit, int) and self.iter_limit >= 1):
            raise DesignError(f"mpc iter_limit must be an integer >= 1, got {self.iter_limit!r}")


DEFAULT_MPC = MpcSettings()
#: Solve times kept by :class:`MpcLaw` for its percentiles (10 s at 1 kHz).
SOLVE_RING = 10_000


def discretize_cost(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, dt_s: float):
    """Exact ZOH discretisation of the plant and of ``integral_0^dt (x'Qx + u'Ru) dt``.

    A (n, n), B (n, m), Q (n, n), R (m, m). Returns ``(Ad, Bd, Qd, Rd, Nd)`` with the step
    cost ``x'Qd x + 2 x'Nd u + u'Rd u`` (Van Loan, 1978: one matrix exponential of the
    augmented system [x; u] with u held)."""
    n, m = B.shape
    Aa = np.zeros((n + m, n + m))
    Aa[:n, :n] = A
    Aa[:n, n:] = B
    Qa = np.zeros((n + m, n + m))
    Qa[:n, :n] = Q
    Qa[n:, n:] = R
    M = np.zeros((2 * (n + m), 2 * (n + m)))
    M[:n + m, :n + m] = -Aa.T
    M[:n + m, n + m:] = Qa
    M[n + m:, n + m:] = Aa
    E = expm(M * dt_s)
    Phi = E[n + m:, n + m:]                      # exp(Aa dt)
    W = Phi.T @ E[:n + m, n + m:]                # integral of exp(Aa't) Qa exp(Aa t)
    W = 0.5 * (W + W.T)
    return Phi[:n, :n], Phi[:n, n:], W[:n, :n], W[n:, n:], W[:n, n:]


@dataclass(frozen=True)
class MpcDesign:
    """The condensed QP of :class:`MpcLaw` for one plant and weights.

    Ad (7, 7), Bd (7,) : the model on the prediction grid; Qd, Rd, Nd : step cost; P (7, 7) :
    terminal cost (DARE); Kd (7,) : the discrete LQR of the same cost, ``u = -Kd x``;
    H (N+1, N+1) : Hessian of ``0.5 z'Hz + f'z`` in z = [u_0..u_{N-1}, slack]; F (N, 7) : the
    inputs' linear term is ``F x0``; S (N, 7), G (N, N) : predicted strokes z1 - z2 at the
    steps 1..N are ``S x0 + G u``; K_lqr (7,) : the continuous design (the fallback law).
    """

    settings: MpcSettings
    Ad: np.ndarray
    Bd: np.ndarray
    Qd: np.ndarray
    Rd: float
    Nd: np.ndarray
    P: np.ndarray
    Kd: np.ndarray
    H: np.ndarray
    F: np.ndarray
    S: np.ndarray
    G: np.ndarray
    K_lqr: np.ndarray
    params: BusSeatParams = field(default=TABLE1)

    @property
    def gain_difference(self) -> float:
        """max_i |Kd_i - K_i| / max_i |K_i|: the discrete LQR of this grid against the
        continuous design [-]."""
        return float(np.max(np.abs(self.Kd - self.K_lqr)) / np.max(np.abs(self.K_lqr)))

    def unconstrained_gain(self) -> np.ndarray:
        """(7,) gain of the QP's first input with no constraint active: ``u0 = -g x0``
        (equals Kd to round-off)."""
        N = self.settings.horizon
        return np.linalg.solve(self.H[:N, :N], self.F)[0]


def design_mpc(p: BusSeatParams = TABLE1, w: BrysonWeights = PAPER_WEIGHTS,
               settings: MpcSettings = DEFAULT_MPC) -> MpcDesign:
    """Build the MPC's QP for plant ``p`` and Bryson weights ``w`` (see module docstring)."""
    import control  # python-control: the discrete Riccati equation

    s = settings
    ss = continuous_model(p)
    Q = ss.C.T @ w.Qy @ ss.C
    Q = 0.5 * (Q + Q.T)          # symmetric to the last bit (see seat_control.lqr)
    R = w.Qu
    Ad, Bd2, Qd, Rd2, Nd2 = discretize_cost(ss.A, ss.B, Q, R, s.step_s)
    Kd2, P, _e = control.dlqr(Ad, Bd2, Qd, Rd2, Nd2)
    Kd = np.asarray(Kd2, dtype=float).reshape(-1)
    P = 0.5 * (np.asarray(P) + np.asarray(P).T)
    Bd, Nd, Rd = Bd2[:, 0], Nd2[:, 0], float(Rd2[0, 0])
    N, n = s.horizon, Ad.shape[0]
    # x_j = Ad^j x0 + sum_{i<j} Ad^(j-1-i) Bd u_i, j = 0..N
    Phi = np.zeros(((N + 1) * n, n))
    Gam = np.zeros(((N + 1) * n, N))
    Aj = np.eye(n)
    for j in range(N + 1):
        Phi[j * n:(j + 1) * n] = Aj
        Aj = Ad @ Aj
    for j in range(1, N + 1):
        Gam[j * n:(j + 1) * n] = Ad @ Gam[(j - 1) * n:j * n]
        Gam[j * n:(j + 1) * n, j - 1] = Bd
    # J = sum_{j<N} (x_j'Qd x_j + 2 x_j'Nd u_j + Rd u_j^2) + x_N'P x_N
    Qbar = np.zeros(((N + 1) * n, (N + 1) * n))
    Nbar = np.zeros(((N + 1) * n, N))
    for j in range(N):
        Qbar[j * n:(j + 1) * n, j * n:(j + 1) * n] = Qd
        Nbar[j * n:(j + 1) * n, j] = Nd
    Qbar[N * n:, N * n:] = P
    Hu = Gam.T @ Qbar @ Gam + Gam.T @ Nbar + Nbar.T @ Gam + Rd * np.eye(N)
    Fu = Gam.T @ Qbar @ Phi + Nbar.T @ Phi
    H = np.zeros((N + 1, N + 1))
    H[:N, :N] = 2.0 * Hu
    H[N, N] = 2.0 * s.stroke_penalty_quadratic + 1e-9 * np.trace(H) / N
    H = 0.5 * (H + H.T)
    c = np.zeros(n)
    c[Z1], c[Z2] = 1.0, -1.0
    S = np.array([c @ Phi[j * n:(j + 1) * n] for j in range(1, N + 1)])
    G = np.array([c @ Gam[j * n:(j + 1) * n] for j in range(1, N + 1)])
    K_lqr = design_lqr(p, w).K
    return MpcDesign(s, Ad, Bd, Qd, Rd, Nd, P, Kd, H, 2.0 * Fu, S, G, K_lqr, p)


class MpcLaw:
    """The MPC as a control law: :meth:`command` maps a state x (7,) [SI] to u in [-1, 1].

    One DAQP workspace, set up at construction; a solve updates the linear term and the
    constraint bounds only. ``realtime``: a solve longer than the settings' time budget gives
    the LQR command (DAQP also stops itself at that budget); offline (default) only a failed
    solve does, so offline results do not depend on the machine's speed.

    Counters: ``solves``, ``fallbacks`` (the LQR command was used), ``stroke_active``
    (solves that had to hold the stroke at its limit: the slack or the stroke bound was
    active), ``solve_s_max`` [s].

    ``stroke_limit_m`` [m] may be changed at any time (it enters the bounds only); the
    fallback LQR command has the stroke guard at the same limit.

    ``level``: the road-level reference (:mod:`seat_control.level`): the QP and the fallback
    see the state relative to the tracked level (the prediction's road is that level).
    """

    name = "mpc"
    active = True

    def __init__(self, design: MpcDesign, realtime: bool = False,
                 level: LevelReference = OFF) -> None:
        import daqp

        self.design = design
        s = design.settings
        N = s.horizon
        self.K = np.ascontiguousarray(design.K_lqr, dtype=float)     # the fallback law
        self.stroke_limit_m = float(s.stroke_limit_m)
        self.stroke_margin_m = float(s.stroke_margin_m)
        self.stroke_taper = 0.8
        self.realtime = bool(realtime)
        # rows: G u + slack >= -L - S x  and  G u - slack <= L - S x, j = 1..N
        A = np.zeros((2 * N, N + 1))
        A[:N, :N] = design.G
        A[:N, N] = 1.0
        A[N:, :N] = design.G
        A[N:, N] = -1.0
        self._A = A
        # simple bounds first (|u_i| <= 1, 0 <= slack), then the 2N general rows
        self._bu = np.concatenate([np.ones(N), [1e3], np.full(2 * N, 1e30)])
        self._bl = np.concatenate([-np.ones(N), [0.0], np.full(2 * N, -1e30)])
        self._f = np.zeros(N + 1)
        self._f[N] = s.stroke_penalty
        self._model = daqp.Model()
        self._model.setup(design.H, self._f, A, self._bu, self._bl)
        self._model.settings = ({"iter_limit": int(s.iter_limit),
                                 "time_limit": float(s.time_budget_s)} if self.realtime
                                else {"iter_limit": int(s.iter_limit)})
        self._budget_s = float(s.time_budget_s) if self.realtime else math.inf
        self._N = N
        self.solves = self.fallbacks = self.stroke_active = 0
        self.solve_s_max = 0.0
        self.solve_s = np.zeros(SOLVE_RING)      # the last SOLVE_RING solve times [s]
        self.last_slack_m = 0.0
        self.last_fallback = False               # the last command was the LQR's
        self._sx = np.zeros(N)
        self.level = level
        self.level_Af, self.level_Bf = level.matrices()
        self.level_s = level_state(level)
        self._xc = np.zeros(7)

    def stroke_bound_m(self) -> float:
        """The stroke the prediction keeps within [m]: ``stroke_limit_m - stroke_margin_m``,
        the margin at most half the limit; infinite (no stroke constraint) for a limit <= 0
        (the stroke guard's "off")."""
        lim = self.stroke_limit_m
        return math.inf if lim <= 0 else lim - min(self.stroke_margin_m, 0.5 * lim)

    def reset(self) -> None:
        """Forget the counters, restart the level reference (a new drive)."""
        self.level_s[:] = level_state(self.level)
        self.solves = self.fallbacks = self.stroke_active = 0
        self.solve_s_max = 0.0
        self.solve_s[:] = 0.0

    def solve_percentiles_s(self, q=(50.0, 99.0)) -> list[float]:
        """Percentiles [s] of the last min(solves, SOLVE_RING) solve times."""
        n = min(self.solves, SOLVE_RING)
        if n == 0:
            return [math.nan for _ in q]
        return [float(v) for v in np.percentile(self.solve_s[:n], q)]

    def _solve(self, x: np.ndarray):
        d, N = self.design, self._N
        L = min(self.stroke_bound_m(), 1e29)      # (no stroke constraint: never binding)
        self._f[:N] = d.F @ x
        self._sx = sx = d.S @ x
        self._bu[N + 1:N + 1 + N] = 1e30
        self._bl[N + 1:N + 1 + N] = -L - sx
        self._bu[N + 1 + N:] = L - sx
        self._bl[N + 1 + N:] = -1e30
        self._model.update(f=self._f, bupper=self._bu, blower=self._bl)
        return self._model.solve()

    def observe(self, x: np.ndarray) -> None:
        """A state not answered (the loop fell behind): step the level reference on it (no
        solve: the receding horizon keeps no other state)."""
        level_relative(self.level_Af, self.level_Bf, self.level_s,
                       np.ascontiguousarray(x, dtype=float), self._xc)

    def command(self, x: np.ndarray) -> float:
        """u in [-1, 1] for state x (7,) [SI]; the LQR command if no optimum in time
        (``last_fallback`` then says so). Steps the level reference."""
        self.last_fallback = False
        if not np.all(np.isfinite(x)):
            return 0.0
        xc = self._xc
        level_relative(self.level_Af, self.level_Bf, self.level_s,
                       np.ascontiguousarray(x, dtype=float), xc)
        x = xc
        t0 = time.perf_counter()
        z, _fval, flag, _info = self._solve(x)
        dt = time.perf_counter() - t0
        self.solve_s[self.solves % SOLVE_RING] = dt
        self.solves += 1
        if dt > self.solve_s_max:
            self.solve_s_max = dt
        self.last_fallback = flag != 1 or dt > self._budget_s
        if self.last_fallback:
            self.fallbacks += 1
            return float(feedback_command(self.K, np.ascontiguousarray(x, dtype=float),
                                          self.stroke_limit_m, self.stroke_taper))
        self.last_slack_m = float(z[self._N])
        strokes = self._sx + self.design.G @ z[:self._N]       # predicted, steps 1..N [m]
        if self.stroke_limit_m > 0 and (self.last_slack_m > 1e-9 or np.max(
                np.abs(strokes)) >= self.stroke_bound_m() * (1 - 1e-9)):
            self.stroke_active += 1
        return float(saturate(z[0], 1.0))

    def as_state_feedback(self) -> StateFeedback:
        """The MPC's unconstrained law ``u = sat(-Kd x)`` (no stroke guard), for comparison."""
        return StateFeedback("lqr-d", self.design.Kd.copy(), stroke_limit_m=0.0)


"""Closed loop with the Kalman filter in the loop and noisy sensors (offline engine).

Timing is that of :func:`seat_control.closed_loop.simulate` and of the nodes: at step k the
sensors read the plant state x[k] (plus seeded white noise), the filter updates its estimate
to x_hat[k|k], the command ``u[k] = sat(-K x_hat[k|k])`` is held over [t_k, t_k+1), the plant
steps ``x[k+1] = Ad x[k] + Bd u[k] + Hd zeta[k]`` and the filter predicts x_hat[k+1|k]. The
filter is a :class:`seat_control.kalman.SteadyStateKalman`, the object a controller node
steps: the compiled loop steps its arrays in place with its kernel
(:func:`seat_control.estimation.kf_step`), stroke guard included.

The sensors measure the *simulated* plant (``model.params``), the filter uses its own design
model (``design.params``), so a mismatched plant (seat wear, driver mass) is simulated honestly.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from seat_sim.discrete import DiscreteModel
from seat_sim.kernels import plant_step, seat_acceleration

from .errors import EstimatorError
from .estimation import KalmanDesign, gain_on_estimate, kf_step_level, measurement_matrix
from .kalman import SteadyStateKalman

__all__ = ["EstimatedTrajectory", "simulate_estimated", "measurement_noise",
           "closed_loop_matrix"]


class EstimatedTrajectory(NamedTuple):
    """Sampled closed-loop response with the estimator in the loop. n samples at ``dt_s``.

    x : (n, 7) true states [SI]; u : (n,) command [-]; accel : (n,) true seat acceleration
    z1ddot [m/s^2] (what ISO 2631 weighs); zeta : (n,) road [m]; dt_s : step [s];
    x_hat : (n, n_est) filtered estimates x_hat[k|k] (``design.state_names``) [SI];
    y : (n, m) noisy measurements fed to the filter, order of ``design.sensors`` [SI].
    """

    x: np.ndarray
    u: np.ndarray
    accel: np.ndarray
    zeta: np.ndarray
    dt_s: float
    x_hat: np.ndarray
    y: np.ndarray


@njit(cache=True)
def _run(Ad, Bd, Hd, Ca, Cm, A, B, C, M, K, Af, Bf, s, xc, x_pred, x_filt, stroke_limit_m,
         stroke_taper, zeta, x0, V, X, U, ACC, XH, Y):
    # A .. stroke_taper: SteadyStateKalman.kernel_args(), x_pred, x_filt, s stepped in place
    n = zeta.shape[0]
    nx = x0.shape[0]
    m = Cm.shape[0]
    x = x0.copy()
    nxt = np.empty_like(x)
    y = np.empty(m)
    for k in range(n):
        X[k, :] = x
        ACC[k] = seat_acceleration(Ca, x)
        for i in range(m):                       # sensors read the true plant (and road)
            acc = V[k, i] + Cm[i, nx] * zeta[k]
            for j in range(nx):
                acc += Cm[i, j] * x[j]
            y[i] = acc
        Y[k, :] = y
        u = kf_step_level(A, B, C, M, K, Af, Bf, s, xc, x_pred, y, x_filt, stroke_limit_m,
                          stroke_taper)
        XH[k, :] = x_filt
        U[k] = u
        plant_step(Ad, Bd, Hd, x, u, zeta[k], nxt)
        x, nxt = nxt, x


def measurement_noise(design: KalmanDesign, n: int, seed: int | Sequence[int] = 0,
                      noise: bool = True) -> np.ndarray:
    """(n, m) seeded white sensor noise with the RMS of ``design.noise_rms`` [SI].

    Standard normals from ``numpy.random.default_rng(seed)`` (an int or a sequence of ints),
    scaled per column; zeros if ``noise`` is False.
    """
    m = design.n_outputs
    if not noise:
        return np.zeros((n, m))
    rng = np.random.default_rng(seed)
    return np.ascontiguousarray(rng.standard_normal((n, m)) * design.noise_rms[None, :])


def simulate_estimated(model: DiscreteModel, design: KalmanDesign, K, zeta_m: np.ndarray,
                       x0: np.ndarray | None = None, *, seed: int | Sequence[int] = 0,
                       noise: bool = True, bias: np.ndarray | None = None,
                       x_hat0: np.ndarray | None = None, stroke_limit_m: float = 0.05,
                       stroke_taper: float = 0.8, level=None) -> EstimatedTrajectory:
    """Simulate a saturated feedback on the Kalman estimate, with sensor noise.

    Parameters
    ----------
    model : DiscreteModel
        The simulated plant (its ``dt_s`` must equal ``design.dt_s``).
    design : KalmanDesign
        The filter (:func:`seat_control.estimation.design_kalman`).
    K : StateFeedback, LQGDesign, array_like, or a stepwise law
        Gain: (7,) on the plant state, (9,) on the physical estimator states or (n,) on the
        whole estimate; missing entries get 0. Or a law object (the MPC, the PID: anything
        with ``command(x)``), stepped in Python on the estimate of the 7 plant states.
    zeta_m : (n,) array_like
        Road elevation under the tyre at t_k [m].
    x0 : (7,) array_like, optional
        True initial state [SI]; default zeros.
    seed : int or sequence of int, keyword
        Seed of the sensor noise (``numpy.random.default_rng``).
    noise : bool, keyword
        False: noise-free sensors (the design still assumes ``design.noise_rms``).
    bias : (m,) array_like, keyword
        Constant offset of each sensor [SI] (e.g. an accelerometer's residual offset); default 0.
    x_hat0 : (n,) array_like, optional
        Prior estimate x_hat[0|-1]; default at rest at level 0 (a real seat does not know its
        absolute height).
    stroke_limit_m, stroke_taper : float, keyword
        The stroke guard on the estimated stroke (:class:`~seat_control.kalman.SteadyStateKalman`);
        the defaults are the controller node's.
    level : LevelReference, keyword
        The road-level reference of a gain law on the estimate (default: ``K``'s own, if it
        is a :class:`~seat_control.feedback.StateFeedback`, else off). A stepwise law brings
        its own (on the estimate of the 7 plant states).

    Returns
    -------
    EstimatedTrajectory
    """
    if abs(model.dt_s - design.dt_s) > 1e-15 * max(1.0, design.dt_s):
        raise EstimatorError(f"model.dt_s ({model.dt_s!r} s) must equal design.dt_s "
                             f"({design.dt_s!r} s)")
    zeta = np.ascontiguousarray(zeta_m, dtype=float).reshape(-1)
    n = zeta.shape[0]
    x0 = np.zeros(7) if x0 is None else np.ascontiguousarray(x0, dtype=float)
    if x0.shape != (7,):
        raise EstimatorError(f"x0 must have shape (7,), got {x0.shape}")
    if x_hat0 is not None and np.shape(x_hat0) != (design.n_states,):
        raise EstimatorError(f"x_hat0 must have shape ({design.n_states},), got "
                             f"{np.shape(x_hat0)}")
    law = K if _is_stepwise(K) else None    # the MPC or the PID: u = law.command(x_hat[:7])
    kf = SteadyStateKalman(design, getattr(law, "K", None) if law is not None else K,
                           stroke_limit_m=stroke_limit_m, stroke_taper=stroke_taper,
                           x_hat0=x_hat0, level=level)
    Cm = np.ascontiguousarray(measurement_matrix(model.params, design.sensors))
    V = measurement_noise(design, n, seed, noise)
    if bias is not None:
        b = np.asarray(bias, dtype=float).reshape(-1)
        if b.shape != (design.n_outputs,) or not np.all(np.isfinite(b)):
            raise EstimatorError(f"bias must be {design.n_outputs} finite values (one per "
                                 f"sensor {design.sensors.sensors}), got {b.tolist()}")
        V = np.ascontiguousarray(V + b[None, :])
    X = np.empty((n, 7))
    U = np.empty(n)
    ACC = np.empty(n)
    XH = np.empty((n, design.n_states))
    Y = np.empty((n, design.n_outputs))
    if law is None:
        _run(model.Ad, model.Bd, model.Hd, model.Ca, Cm, *kf.kernel_args(), zeta, x0, V, X,
             U, ACC, XH, Y)
    else:
        _run_stepwise(model, Cm, kf, law, zeta, x0, V, X, U, ACC, XH, Y)
    return EstimatedTrajectory(X, U, ACC, zeta, model.dt_s, XH, Y)


def _is_stepwise(K) -> bool:
    """A law object with its own computation (``command(x)``), not a gain."""
    from .feedback import StateFeedback
    return hasattr(K, "command") and not isinstance(K, StateFeedback)


def _run_stepwise(model, Cm, kf, law, zeta, x0, V, X, U, ACC, XH, Y) -> None:
    """The loop of :func:`_run` for a stepwise law, in Python: the filter's update, the law
    on the estimate of the 7 plant states, the filter's predict with the command held (what
    the controller node does with ``estimator: kalman``)."""
    from seat_sim.kernels import plant_step as step
    law.reset()
    nx = x0.shape[0]
    x = x0.copy()
    nxt = np.empty_like(x)
    Cx, Cz = np.ascontiguousarray(Cm[:, :nx]), np.ascontiguousarray(Cm[:, nx])
    for k in range(zeta.shape[0]):
        X[k] = x
        ACC[k] = seat_acceleration(model.Ca, x)
        y = Cx @ x + Cz * zeta[k] + V[k]
        Y[k] = y
        xf = kf.update(y)
        u = law.command(xf[:nx])
        kf.predict(u)
        XH[k] = xf
        U[k] = u
        step(model.Ad, model.Bd, model.Hd, x, u, zeta[k], nxt)
        x, nxt = nxt, x


def closed_loop_matrix(model: DiscreteModel, design: KalmanDesign, K) -> np.ndarray:
    """Transition of the unsaturated loop plant + filter, state ``[x[k]; x_hat[k|k-1]]``.

    With ``x_filt = x_pred + M (Cm x - C x_pred)`` (Cm: the simulated plant's sensors),
    ``u = -K x_filt``, ``x[k+1] = Ad x + Bd u`` and ``x_pred' = A x_filt + B u``, the road
    being an external input. For ``model.params == design.params`` its eigenvalues are those
    of the plant under ``-K`` and of the filter (separation principle); for a mismatched plant
    they tell whether the loop stays stable.

    Returns
    -------
    (16, 16) ndarray
        Spectral radius < 1 means stable.
    """
    Kv = gain_on_estimate(K, design.n_states)
    Cm = measurement_matrix(model.params, design.sensors)[:, :7]
    n, ne = 7, design.n_states
    Fx = design.M @ Cm                              # x_filt = Fx x + Fp x_pred
    Fp = np.eye(ne) - design.M @ design.C
    ux, up = -Kv @ Fx, -Kv @ Fp                     # u = ux x + up x_pred
    Acl = np.zeros((n + ne, n + ne))
    Acl[:n, :n] = model.Ad + np.outer(model.Bd, ux)
    Acl[:n, n:] = np.outer(model.Bd, up)
    Acl[n:, :n] = design.A @ Fx + np.outer(design.B, ux)
    Acl[n:, n:] = design.A @ Fp + np.outer(design.B, up)
    return Acl

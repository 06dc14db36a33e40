"""Compiled (numba) step of the discrete plant: the one implementation used by the offline
engine and the simulator node.

All arrays are float64 and C-contiguous. Shapes: Ad (7, 7), Bd (7,), Hd (7,), x (7,).
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["plant_step", "seat_acceleration", "open_loop"]


@njit(cache=True, fastmath=False)
def plant_step(Ad, Bd, Hd, x, u, zeta_m, out):
    """``out = Ad x + Bd u + Hd zeta`` (one ZOH step). ``out`` must not alias ``x``."""
    n = x.shape[0]
    for i in range(n):
        acc = Bd[i] * u + Hd[i] * zeta_m
        for j in range(n):
            acc += Ad[i, j] * x[j]
        out[i] = acc


@njit(cache=True, fastmath=False)
def seat_acceleration(Ca, x):
    """Seat vertical acceleration z1ddot = Ca . x [m/s^2] (no feedthrough: Fa is a state)."""
    acc = 0.0
    for j in range(x.shape[0]):
        acc += Ca[j] * x[j]
    return acc


@njit(cache=True, fastmath=False)
def open_loop(Ad, Bd, Hd, x0, u, zeta_m, X):
    """Step the plant from ``x0`` under given inputs: ``X[0] = x0``, ``X[k+1] = Ad X[k] +
    Bd u[k] + Hd zeta[k]`` for k < n = len(u). u (n,) [-], zeta_m (n,) [m], X (n + 1, 7).

    The same arithmetic as the simulator node's loop (:func:`plant_step`), so replaying the
    commands a plant applied reproduces its states to the last bit.
    """
    X[0, :] = x0
    for k in range(u.shape[0]):
        plant_step(Ad, Bd, Hd, X[k], u[k], zeta_m[k], X[k + 1])


def warm_up() -> None:
    """Compile (or load from cache) the kernels before entering a real-time loop."""
    A = np.eye(7)
    b = np.zeros(7)
    out = np.zeros(7)
    plant_step(A, b, b, b, 0.0, 0.0, out)
    seat_acceleration(b, b)

"""Vertical tyre force (eq. 26) and loss of contact.

The paper prints ``Z = Z_st + k3 (z3 - zeta)``. With positive-up coordinates (as in eq. 3,
where the tyre pushes the wheel with ``-k3 (z3 - zeta)``) the contact force on the wheel is
``Z = Z_st - k3 (z3 - zeta)``: a wheel lifted above the road unloads the tyre. The sign in the
printed eq. (26) only mirrors the dynamic part; see docs/model.md.
"""
from __future__ import annotations

import numpy as np

from .errors import ParameterError
from .model import Z3
from .params import TABLE1, BusSeatParams

__all__ = ["dynamic_tyre_force_n", "total_tyre_force_n", "lost_contact", "time_off_road"]


def dynamic_tyre_force_n(x: np.ndarray, zeta_m: np.ndarray | float, p: BusSeatParams = TABLE1):
    """Dynamic tyre force Z_dyn = -k3 (z3 - zeta) [N], positive = more compression.

    x : (..., 7) state(s) [SI]; zeta_m : road elevation(s) [m], broadcastable to x[..., 0].
    """
    x = np.asarray(x)
    return -p.k3 * (x[..., Z3] - np.asarray(zeta_m))


def total_tyre_force_n(x: np.ndarray, zeta_m, p: BusSeatParams = TABLE1):
    """Total vertical tyre force Z = Z_st + Z_dyn [N] (eq. 26, positive-up sign)."""
    return p.static_tyre_force_n + dynamic_tyre_force_n(x, zeta_m, p)


def lost_contact(total_force_n) -> np.ndarray:
    """True where the wheel has left the road (total tyre force <= 0)."""
    return np.asarray(total_force_n) <= 0.0


def time_off_road(total_force_n, dt_s: float) -> tuple[float, float]:
    """Time the wheel is off the road: ``(seconds, fraction of the record)``.

    total_force_n : (n,) total tyre force Z [N], one sample every ``dt_s`` [s]; each sample
    with :func:`lost_contact` counts ``dt_s``. The fraction is of the n samples (0 for none).
    While Z <= 0 the linear tyre spring pulls the wheel down to the road: the model is no
    longer valid there (docs/fidelity.md, section 3.1).
    """
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ParameterError(f"dt_s must be a finite number > 0 s, got {dt_s!r}")
    off = lost_contact(total_force_n)
    n = int(np.count_nonzero(off))
    return n * float(dt_s), (n / off.size if off.size else 0.0)

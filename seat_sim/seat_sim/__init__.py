"""Plant of the active seat stack: the 3-DOF quarter bus with an actuated seat (Sekulic).

Core modules (no ROS): :mod:`.params` (Table 1), :mod:`.model` (eqs. 1-8),
:mod:`.discrete` (exact ZOH), :mod:`.kernels` (compiled step), :mod:`.tyre` (eq. 26).
ROS adapters live in :mod:`seat_sim.nodes`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from seat_common.lazy import lazy_exports

from .errors import ParameterError

if TYPE_CHECKING:
    from .discrete import DiscreteModel, discretize
    from .model import (N_STATES, STATE_NAMES, STATE_UNITS, continuous_model,
                        damped_natural_frequencies_hz, equilibrium_state)
    from .params import GRAVITY_M_S2, TABLE1, BusSeatParams

#: public name -> the submodule that defines it, imported on first use (PEP 562): importing
#: a light submodule (errors, interfaces, paramspec) does not load scipy or numba
_LAZY = {
    **dict.fromkeys(("DiscreteModel", "discretize"), "discrete"),
    **dict.fromkeys(("N_STATES", "STATE_NAMES", "STATE_UNITS", "continuous_model",
                     "damped_natural_frequencies_hz", "equilibrium_state"), "model"),
    **dict.fromkeys(("GRAVITY_M_S2", "TABLE1", "BusSeatParams"), "params"),
}


__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY)


__all__ = [
    "BusSeatParams", "TABLE1", "GRAVITY_M_S2", "ParameterError", "continuous_model",
    "damped_natural_frequencies_hz", "equilibrium_state", "discretize", "DiscreteModel",
    "N_STATES", "STATE_NAMES", "STATE_UNITS",
]

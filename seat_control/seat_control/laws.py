"""Names and defaults of the control laws, as plain values (no numba, no python-control):
what the controller node's parameters and the launcher's options accept."""
from __future__ import annotations

__all__ = ["CONTROLLERS", "DEFAULT_CONTROLLER", "DEFAULT_SKYHOOK_C"]

#: Names accepted by ``--controller`` and the controller's ``controller`` parameter.
CONTROLLERS = ("lqr", "lqr-paper", "skyhook", "passive")
DEFAULT_CONTROLLER = "lqr"
#: Default sky-hook damping coefficient [N s/m].
DEFAULT_SKYHOOK_C = 2000.0

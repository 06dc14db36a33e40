"""Errors of the recorder and the bridge. Each is a ``ValueError`` naming the bad input."""
from __future__ import annotations

__all__ = ["TelemetryError"]


class TelemetryError(ValueError):
    """A bad parameter or an uninstalled message type of the recorder or the bridge."""

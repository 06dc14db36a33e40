"""Checks of the road events' numbers (no ROS): one-line :class:`RoadError` messages that
name the class, the field and the value, in metres."""
from __future__ import annotations

import math

from .errors import RoadError

__all__ = ["MAX_EVENT_HEIGHT_M", "number", "length", "height", "set_fields"]

#: Plausibility limit of a hump's, pothole's or step's height or depth [m]; a larger value is
#: almost certainly in mm.
MAX_EVENT_HEIGHT_M = 1.0


def number(cls: str, name: str, v: object, unit: str = "m") -> float:
    """``v`` as a finite float, or RoadError naming ``cls.name``."""
    ok = not isinstance(v, bool)
    if ok:
        try:
            f = float(v)  # type: ignore[arg-type]
            ok = math.isfinite(f)
        except (TypeError, ValueError):
            ok = False
    if not ok:
        raise RoadError(f"{cls}.{name} must be a finite number in {unit}, got {v!r}")
    return f


def length(cls: str, name: str, v: object) -> float:
    """A finite length > 0 m."""
    f = number(cls, name, v)
    if f <= 0.0:
        raise RoadError(f"{cls}.{name} must be a finite number > 0 m, got {v!r}")
    return f


def height(cls: str, name: str, v: object, *, signed: bool = False) -> float:
    """A height (> 0 m, or nonzero when ``signed``) within :data:`MAX_EVENT_HEIGHT_M`."""
    f = number(cls, name, v)
    if signed and f == 0.0:
        raise RoadError(f"{cls}.{name} must be a finite nonzero number in m, got {v!r}")
    if not signed and f <= 0.0:
        raise RoadError(f"{cls}.{name} must be a finite number > 0 m, got {v!r}")
    if abs(f) > MAX_EVENT_HEIGHT_M:
        raise RoadError(f"{cls}.{name} {v!r} m exceeds the plausibility limit "
                        f"{MAX_EVENT_HEIGHT_M:g} m (is it in mm?)")
    return f


def set_fields(obj: object, **values: object) -> None:
    """Set the fields of a frozen dataclass (its validated values)."""
    for k, v in values.items():
        object.__setattr__(obj, k, v)

"""Node parameter specifications as plain values (no rclpy).

Each node declares its ROS parameters from a tuple of :class:`ParamSpec`; the launcher uses
the same tuples to validate a params file before it starts anything (an unknown key is an
error, never silently ignored).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["ParamSpec", "RT_PARAMS", "LIFECYCLE_PARAMS", "validate_value", "ParamSpecError"]


class ParamSpecError(ValueError):
    """A parameter value does not fit its specification (names the parameter)."""


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default (its type is the parameter's type), unit, range.

    ``lo``/``hi`` are inclusive bounds (None = open); ``lo_open`` makes the lower bound
    strict (e.g. a mass must be > 0). ``choices`` restricts string parameters. ``length``
    fixes the length of an array parameter.
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None
    allow_empty: bool = False

    @property
    def kind(self) -> type:
        return type(self.default)


def validate_value(spec: ParamSpec, value: Any, where: str = "") -> Any:
    """Check ``value`` against ``spec``; return it (ints widened to float for floats)."""
    pre = f"{where}: " if where else ""
    unit = f" {spec.unit}" if spec.unit else ""

    def fail(msg: str):
        raise ParamSpecError(f"{pre}parameter {spec.name} {msg}, got {value!r}")

    kind = spec.kind
    if kind is bool:
        if not isinstance(value, bool):
            fail("must be true or false")
        return value
    if kind is str:
        if not isinstance(value, str):
            fail("must be a string")
        if spec.choices and value not in spec.choices:
            fail(f"must be one of {', '.join(spec.choices)}")
        return value
    if kind in (list, tuple) and spec.default and isinstance(spec.default[0], str):
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            fail("must be a list of strings")
        return list(value)
    if kind in (list, tuple):
        if not isinstance(value, (list, tuple)):
            fail("must be a list of numbers")
        if spec.length is not None and len(value) != spec.length and not (
                spec.allow_empty and len(value) == 0):
            fail(f"must have {spec.length} values")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                fail("must hold finite numbers")
            out.append(float(v))
        return out
    # numbers
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(f"must be a number{unit}")
    if kind is int and not isinstance(value, int):
        fail("must be an integer")
    if not math.isfinite(value):
        fail("must be finite")
    if spec.lo is not None and (value <= spec.lo if spec.lo_open else value < spec.lo):
        fail(f"must be {'>' if spec.lo_open else '>='} {spec.lo:g}{unit}")
    if spec.hi is not None and value > spec.hi:
        fail(f"must be <= {spec.hi:g}{unit}")
    return float(value) if kind is float else value


#: Real-time settings every 1 kHz node accepts (applied when permitted, warned otherwise).
RT_PARAMS = (
    ParamSpec("rt_priority", 0, "SCHED_FIFO priority of the loop thread (0 = off)", "", 0, 99),
    ParamSpec("cpu_affinity", -1, "CPU core to pin the loop thread to (-1 = off)", "", -1, 1023),
    ParamSpec("lock_memory", False, "mlockall(MCL_CURRENT|MCL_FUTURE|MCL_ONFAULT) at start-up: "
              "pages stay resident once touched"),
    ParamSpec("nice", 0, "nice value of the whole process at start-up (0 = unchanged; the "
              "real-time profile gives the nodes around the loop +10)", "", -20, 19),
    ParamSpec("freeze_gc", True, "gc.freeze() after start-up and disable gc in the loop"),
    ParamSpec("rt_middleware_priority", 0,
              "SCHED_FIFO priority of this process's middleware threads (Fast DDS threads named "
              "dds.*: shared-memory and UDP receive, events), not pinned; keep it below "
              "rt_priority (0 = off)", "", 0, 99),
    ParamSpec("rt_executor_priority", 0,
              "SCHED_FIFO priority of the process's main (executor) thread, not pinned; it holds "
              "the GIL the loop thread needs, so a descheduled executor delays the loop; keep it "
              "below rt_middleware_priority (0 = off)", "", 0, 99),
)


#: The managed nodes' own parameter (seat_common.lifecycle.ManagedNode).
LIFECYCLE_PARAMS = (
    ParamSpec("autostart", True,
              "configure and activate at start-up; false: wait for the lifecycle "
              "transitions (seatstack lifecycle NODE configure|activate)"),
)

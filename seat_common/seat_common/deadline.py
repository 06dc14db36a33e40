"""Absolute-deadline pacing of a fixed-rate loop (as ros2_control's loop does), no ROS.

Shared by the simulator node and the hardware emulator.
"""
from __future__ import annotations

import time

__all__ = ["wait_for_deadline"]


def wait_for_deadline(deadline_ns: int, dt_ns: int) -> tuple[int, int]:
    """Sleep until ``deadline_ns`` (``time.monotonic_ns`` clock); return ``(now_ns, n_steps)``.

    ``n_steps`` is 1 on time, or 1 + the number of whole periods ``dt_ns`` [ns] missed after an
    overrun: the caller integrates those steps and skips forward instead of bursting.
    """
    now = time.monotonic_ns()
    if deadline_ns > now:
        time.sleep((deadline_ns - now) * 1e-9)
        now = time.monotonic_ns()
    late = now - deadline_ns
    return now, (1 + late // dt_ns) if late >= dt_ns else 1

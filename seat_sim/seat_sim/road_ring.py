"""The road under the plant: samples by index k, filled from the road node's chunks (no ROS).

A chunk is ``(t_ns (n,), z (n,), has_z (n,))``: stamps [ns] on the plant's step grid, road
elevation [m], and whether each point carries an elevation. A non-finite elevation is
replaced by the sample before it (0 at k = 0). ``hi`` is the highest index received
contiguously from 0; a step beyond it is *late* and holds the last sample received.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["RoadRing", "ROAD_RING_SAMPLES"]

#: samples kept (131 s at 1 kHz): the road node runs a few seconds ahead at most
ROAD_RING_SAMPLES = 1 << 17


class RoadRing:
    """Road samples [m] by step index, for a plant stepping every ``dt_ns`` [ns]."""

    def __init__(self, dt_ns: int, size: int = ROAD_RING_SAMPLES) -> None:
        self.dt_ns, self.size = int(dt_ns), int(size)
        self.z = np.zeros(self.size)
        self.hi = -1

    def put(self, t_ns: np.ndarray, z: np.ndarray, has_z: np.ndarray) -> None:
        """Store one chunk (see the module docstring)."""
        if t_ns.size == 0:
            return
        k0 = int(round(int(t_ns[0]) / self.dt_ns))
        ring, n = self.z, self.size
        for i in np.flatnonzero(has_z).tolist():
            zi = z[i]
            if not math.isfinite(zi):
                zi = ring[(k0 + i - 1) % n] if k0 + i > 0 else 0.0
            ring[(k0 + i) % n] = zi
        if k0 <= self.hi + 1:
            self.hi = max(self.hi, k0 + t_ns.size - 1)

    def late(self, k: int) -> bool:
        """Sample k has not been received yet."""
        return k > self.hi

    def at(self, k: int) -> float:
        """The road under step k [m]; a late step holds the last sample received (0 before
        the first)."""
        if k > self.hi:
            return self.z[self.hi % self.size] if self.hi >= 0 else 0.0
        return self.z[k % self.size]

    def sample_at(self, k: int) -> float:
        """The road under sample k as published with it [m] (k clipped to what arrived)."""
        return self.z[min(k, max(self.hi, 0)) % self.size]

"""What every 1 kHz loop thread shares (no rclpy): the garbage collector kept out of the
loop, and the ring of command latencies with its percentiles."""
from __future__ import annotations

import gc

import numpy as np

__all__ = ["freeze_gc", "LatencyRing"]


def freeze_gc() -> None:
    """Collect once, move every object alive now out of the collector's generations
    (``gc.freeze``), and disable automatic collection: a loop that allocates little never
    pauses for a scan of the start-up objects. Call it on the loop thread, after start-up."""
    gc.collect()
    gc.freeze()
    gc.disable()


class LatencyRing:
    """The newest ``size`` latencies [ns], preallocated (no allocation per sample)."""

    def __init__(self, size: int = 1 << 14) -> None:
        self.values_ns = np.zeros(size, dtype=np.int64)
        self.count = 0

    def add(self, latency_ns: int) -> None:
        self.values_ns[self.count % self.values_ns.shape[0]] = latency_ns
        self.count += 1

    def percentiles_ms(self) -> dict[str, float]:
        """``latency_p50_ms`` and ``latency_p99_ms`` of the ring [ms] (nearest rank), or {}
        before the first sample. Sorts up to ``size`` values: call it at diagnostics rate."""
        n = min(self.count, self.values_ns.shape[0])
        if not n:
            return {}
        lat = np.sort(self.values_ns[:n]) * 1e-6
        return {"latency_p50_ms": float(lat[n // 2]),
                "latency_p99_ms": float(lat[min(n - 1, int(0.99 * n))])}

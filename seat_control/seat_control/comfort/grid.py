"""Samples missing from a uniformly sampled record, filled by linear interpolation.

The plant skips samples in a bounded catch-up after an overrun (docs/performance.md); the
Wk filter assumes a uniform time base, and a record whose gaps are closed up as if it were
contiguous is weighted as a faster signal (its a_w RMS biased high). The replay analysis, the
run summary and the live monitor fill the gaps the same way, with this module.
"""
from __future__ import annotations

import numpy as np

__all__ = ["fill_gaps", "GapFiller", "MAX_FILL_SAMPLES"]

#: longest gap filled [samples]: 1 s at 1 kHz. A longer one is a new drive or a stopped
#: plant, not an overrun: the record is joined there as it is.
MAX_FILL_SAMPLES = 1000


def fill_gaps(k: np.ndarray, a: np.ndarray,
              max_fill: int = MAX_FILL_SAMPLES) -> tuple[np.ndarray, int]:
    """``a`` [any unit] at increasing integer sample indices ``k`` (shape (n,)), on the full
    grid from ``k[0]`` with every missing sample of a gap of at most ``max_fill`` samples
    interpolated linearly; returns ``(values, n_filled)``. A longer gap, or a step that does
    not increase (a restarted stream), is joined as recorded."""
    k = np.asarray(k, dtype=np.int64)
    a = np.asarray(a, dtype=float)
    if k.size < 2:
        return a, 0
    step = np.diff(k)
    fill = np.where((step > 1) & (step - 1 <= max_fill), step - 1, 0)
    n = int(fill.sum())
    if n == 0:
        return a, 0
    # the position of each recorded sample on the filled grid; interpolate between them
    pos = np.concatenate(([0], np.cumsum(fill + 1)))
    grid = np.arange(pos[-1] + 1)
    return np.interp(grid, pos, a), n


class GapFiller:
    """:func:`fill_gaps` on a stream, batch by batch: a gap between two batches is filled
    from the last sample of the one before."""

    def __init__(self, max_fill: int = MAX_FILL_SAMPLES) -> None:
        self.max_fill = max_fill
        self.last_k = None
        self.last_a = 0.0
        self.filled = 0                  #: samples filled so far

    def push(self, k: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The batch (``k`` increasing, after every earlier batch's) with its gaps, and the
        gap before it, filled."""
        k = np.asarray(k, dtype=np.int64)
        a = np.asarray(a, dtype=float)
        if k.size == 0:
            return a
        if self.last_k is None:
            out, n = fill_gaps(k, a, self.max_fill)
        else:
            out, n = fill_gaps(np.concatenate(([self.last_k], k)),
                               np.concatenate(([self.last_a], a)), self.max_fill)
            out = out[1:]
        self.filled += n
        self.last_k, self.last_a = int(k[-1]), float(a[-1])
        return out

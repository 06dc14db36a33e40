"""Gaps in an accelerometer record (samples the plant skipped in a bounded catch-up) are
filled before the Wk weighting, by one implementation (seat_control.comfort.grid) that the
live monitor, the run summary and the replay analysis share.

The reference is the record without gaps: filling must give back its a_w RMS, where joining
the recorded samples as if contiguous (what the monitor did before) is biased."""
from __future__ import annotations

import numpy as np
import pytest

from seat_control.comfort import GapFiller, StreamingComfort, evaluate, fill_gaps

FS = 1000.0


def _record(seconds: float = 20.0, seed: int = 4):
    """A seat-like vertical acceleration [m/s^2]: 1, 2 and 8 Hz tones plus noise (most of
    its power below 4 Hz, where Wk rises with frequency), and the sample indices left after
    bursts of 2-40 skipped samples (about 30 % of them)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    t = np.arange(n) / FS
    a = (0.3 * np.sin(2 * np.pi * 1.0 * t) + 0.2 * np.sin(2 * np.pi * 2.0 * t + 1.0)
         + 0.05 * np.sin(2 * np.pi * 8.0 * t) + 0.01 * rng.standard_normal(n))
    keep = np.ones(n, bool)
    i = 2000
    while i < n - 100:
        gap = int(rng.integers(2, 41))
        keep[i:i + gap] = False
        i += gap + int(rng.integers(20, 80))
    return a, np.flatnonzero(keep)


def test_filled_record_gives_the_gapless_a_w_and_joining_it_does_not():
    a, k = _record()
    assert 0.2 < 1 - k.size / a.size < 0.4
    truth = evaluate(a, FS).aw_rms
    joined = evaluate(a[k], FS).aw_rms
    filled, n = fill_gaps(k, a[k])
    assert n == a.size - k.size and filled.size == a.size
    assert abs(joined / truth - 1) > 0.03                 # the bias the filling removes
    assert evaluate(filled, FS).aw_rms == pytest.approx(truth, rel=0.005)


def test_the_stream_filler_across_batches_equals_the_whole_record_filled():
    a, k = _record(seconds=8.0, seed=9)
    whole, _ = fill_gaps(k, a[k])
    gf = GapFiller()
    sc = StreamingComfort(FS)
    parts = []
    for chunk in np.array_split(np.arange(k.size), 37):   # gaps also fall between batches
        out = gf.push(k[chunk], a[k[chunk]])
        parts.append(out)
        sc.push_block(out)
    assert np.array_equal(np.concatenate(parts), whole)
    assert gf.filled == a.size - k.size
    assert sc.metrics().aw_rms == pytest.approx(evaluate(whole, FS).aw_rms, rel=1e-9)


def test_a_long_gap_or_a_restart_is_joined_as_recorded():
    k = np.array([0, 1, 2, 5, 5000, 5001, 3, 4])
    a = np.arange(k.size, dtype=float)
    out, n = fill_gaps(k, a, max_fill=1000)
    # 2 samples filled between 2 and 5; the 4995-sample gap and the step back are joined
    assert n == 2
    assert out.tolist() == [0.0, 1.0, 2.0, 2 + 1 / 3, 2 + 2 / 3, 3.0, 4.0, 5.0, 6.0, 7.0]

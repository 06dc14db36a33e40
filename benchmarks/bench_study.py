"""Benchmark: the study's closed-loop simulation vs a plain one-sample-at-a-time Python loop.

Both step the same ZOH model with the same saturated LQR on the same roads (the 14 scenarios,
passive and active, 250 m each). Prints wall times (best of N repeats), their ratio, and the
time of a full `seatstack study` with figures. Goal: >= 100x, and the study <= 30 s.

    .venv/bin/python benchmarks/bench_study.py [--repeats 3]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

import numpy as np

from seat_control.closed_loop import simulate, simulate_reference_python
from seat_study.engine import PAPER_SCENARIOS, Scenario, controller_for, road_samples
from seat_sim import TABLE1, discretize


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-study", action="store_true")
    a = ap.parse_args()
    model = discretize(TABLE1, 1e-3)
    cases = []
    for cls, v in PAPER_SCENARIOS:
        for ctrl in ("passive", "lqr"):
            sc = Scenario(road_class=cls, speed_kmh=v, controller=ctrl)
            cases.append((road_samples(sc), controller_for(sc)))
    n_steps = sum(len(z) for z, _ in cases)
    simulate(model, cases[0][1], cases[0][0][:10])  # compile / load the numba cache

    def fast():
        for z, law in cases:
            simulate(model, law, z)

    def plain():
        for z, law in cases:
            simulate_reference_python(model, law, z)

    def best(fn, repeats):
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        return min(ts), np.median(ts)

    tf, tf_med = best(fast, max(a.repeats, 5))
    tp, tp_med = best(plain, a.repeats)
    print(f"{len(cases)} runs, {n_steps} steps in total")
    print(f"compiled closed loop : best {tf * 1e3:8.1f} ms  median {tf_med * 1e3:8.1f} ms  "
          f"({n_steps / tf / 1e6:.1f} M steps/s)")
    print(f"plain Python loop    : best {tp * 1e3:8.1f} ms  median {tp_med * 1e3:8.1f} ms  "
          f"({n_steps / tp / 1e6:.3f} M steps/s)")
    print(f"speed-up (best/best) : {tp / tf:8.0f} x   (goal >= 100 x)")
    if not a.skip_study:
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "seatstack.cli", "study", "--out", d,
                            "--quiet"], check=True, capture_output=True)
            print(f"seatstack study with figures: {time.perf_counter() - t:.1f} s  (goal <= 30 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

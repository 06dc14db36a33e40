"""Benchmark: the study's closed-loop simulation vs a plain one-sample-at-a-time Python loop.

Both step the same ZOH model with the same saturated LQR (on absolute heights: the plain
loop has no road-level reference) on the same roads (the 14 scenarios, passive and active,
250 m each). Prints wall times (best of N repeats), their ratio, and the
time of a full `seatstack study` with figures. Goal: >= 100x, and the study <= 30 s.
The figures are written to ``benchmarks/results/bench_study.json`` and ``.md``
(seat_common.results).

    .venv/bin/python benchmarks/bench_study.py [--repeats 3] [--results DIR]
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


#: the goals: the compiled loop at least this many times faster, the study within [s]
GOAL_SPEEDUP = 100.0
GOAL_STUDY_S = 30.0


def results_rows(f: dict) -> list[dict]:
    """The figures as table rows: figure, value, goal."""
    rows = [
        {"figure": "runs / steps in all", "value": f"{f['runs']} / {f['steps']}", "goal": ""},
        {"figure": "compiled closed loop, best / median [ms]",
         "value": f"{f['compiled_best_s'] * 1e3:.1f} / {f['compiled_median_s'] * 1e3:.1f}",
         "goal": ""},
        {"figure": "compiled closed loop [M steps/s]",
         "value": f["steps"] / f["compiled_best_s"] / 1e6, "goal": ""},
        {"figure": "plain Python loop, best / median [ms]",
         "value": f"{f['plain_best_s'] * 1e3:.1f} / {f['plain_median_s'] * 1e3:.1f}",
         "goal": ""},
        {"figure": "plain Python loop [M steps/s]",
         "value": f["steps"] / f["plain_best_s"] / 1e6, "goal": ""},
        {"figure": "speed-up (best / best) [x]", "value": f["speedup"],
         "goal": f">= {GOAL_SPEEDUP:g}"},
    ]
    if f.get("study_s") is not None:
        rows.append({"figure": "`seatstack study` with figures [s]", "value": f["study_s"],
                     "goal": f"<= {GOAL_STUDY_S:g}"})
    return rows


def write(f: dict, out_dir=None, argv=None, commit_id=None):
    """The figures as JSON and a Markdown table (seat_common.results)."""
    from seat_common.results import write_results
    return write_results(
        "bench_study", f, results_rows(f), out_dir=out_dir, argv=argv, commit_id=commit_id,
        title="The study's closed loop: compiled vs a plain Python loop",
        notes="Both step the same ZOH model with the same saturated LQR (on absolute "
              "heights) on the same roads (the 14 scenarios, passive and LQR, 250 m each), "
              "in one process; best and "
              "median of the repeats. The study: a whole `seatstack study` with its figures, "
              "as a subprocess.")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-study", action="store_true")
    ap.add_argument("--results", default=None, metavar="DIR",
                    help="where the JSON and Markdown of the figures go [benchmarks/results]")
    a = ap.parse_args(argv)
    model = discretize(TABLE1, 1e-3)
    cases = []
    for cls, v in PAPER_SCENARIOS:
        for ctrl in ("passive", "lqr"):
            # on absolute heights (level reference off): the plain loop's law
            sc = Scenario(road_class=cls, speed_kmh=v, controller=ctrl, level_corner_hz=0.0)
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
    print(f"speed-up (best/best) : {tp / tf:8.0f} x   (goal >= {GOAL_SPEEDUP:g} x)")
    study_s = None
    if not a.skip_study:
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "seatstack.cli", "study", "--out", d,
                            "--quiet"], check=True, capture_output=True)
            study_s = time.perf_counter() - t
            print(f"seatstack study with figures: {study_s:.1f} s  (goal <= {GOAL_STUDY_S:g} s)")
    figures = {"runs": len(cases), "steps": n_steps, "repeats": a.repeats,
               "compiled_best_s": tf, "compiled_median_s": float(tf_med),
               "plain_best_s": tp, "plain_median_s": float(tp_med), "speedup": tp / tf,
               "study_s": study_s}
    paths = write(figures, out_dir=a.results,
                  argv=sys.argv if argv is None else ["bench_study.py", *argv])
    print("results: " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The road-level reference's cost and effect, as the tables of docs/controllers.md
("Road level").

    .venv/bin/python tools/level_cost.py                      # default corner, 5 seeds
    .venv/bin/python tools/level_cost.py --corner 0.1 --seeds 0-2

Prints two Markdown tables: (1) each controller's a_w, peak stroke and peak command with the
reference on against the same drives on absolute heights (the paper's 14 scenarios x seeds,
250 m); (2) each controller's mean command and stroke after a 5 and a 10 cm step and on a
6 % grade, with the full state and on the Kalman estimate (seat_study.level). About
10 minutes for 5 seeds on one core of the 2-core machine, most of it the MPC.
"""
from __future__ import annotations

import argparse
import sys

from rich.progress import Progress

from seat_study.level import RISE_EVENTS, cost_summary, level_cost, rise_response

CONTROLLERS = ("lqr", "mpc", "pid", "skyhook", "lqg")


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    try:
        return list(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise SystemExit(f"ERROR: --seeds must be N or N-M, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--corner", type=float, default=None, help="corner [Hz] (default: the "
                   "controllers' default)")
    p.add_argument("--seeds", default="0-4", help="road seeds, N or N-M [0-4]")
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    a = p.parse_args(argv)
    names = [c.strip() for c in a.controllers.split(",") if c.strip()]
    with Progress(transient=True) as bar:
        task = bar.add_task("drives", total=1)
        rows = level_cost(names, _seeds(a.seeds), corner_hz=a.corner,
                          progress=lambda d, t: bar.update(task, completed=d, total=t))
    print("| controller | a_w vs absolute heights, mean | per scenario, lowest .. highest "
          "| peak stroke | peak command |")
    print("|---|---|---|---|---|")
    for name, s in cost_summary(rows).items():
        print(f"| `{name}` | {s['aw_change_pct']:+.2f} % | {s['aw_change_scenario_min_pct']:+.2f}"
              f" .. {s['aw_change_scenario_max_pct']:+.2f} % | {s['stroke_max_change_pct']:+.1f}"
              f" % | {s['u_max_change_pct']:+.1f} % |")
    print()
    labels = list(RISE_EVENTS)
    print("| controller | " + " | ".join(f"{lb}: mean u, stroke" for lb in labels) + " |")
    print("|---|" + "---|" * len(labels))
    kw = {} if a.corner is None else {"level_corner_hz": a.corner}
    for est in ("none", "kalman"):
        for name in names:
            cells = []
            for lb in labels:
                u, s = rise_response(name, lb, estimator=est, **kw)
                cells.append(f"{u:+.3f}, {s * 1e3:+.2f} mm")
            tag = name if est == "none" else f"{name} + kalman"
            print(f"| `{tag}` | " + " | ".join(cells) + " |")
    for name in ("lqr-paper",):
        cells = []
        for lb in labels:
            u, s = rise_response(name, lb)
            cells.append(f"{u:+.3f}, {s * 1e3:+.2f} mm")
        print(f"| `{name}` | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

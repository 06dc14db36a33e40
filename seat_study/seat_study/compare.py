"""``seatstack study --compare``: every controller on the paper's random roads and on humps.

Scenarios (:func:`compare_scenarios`):

* ``random``: the paper's 14 (ISO 8608 class, speed) drives of ``distance_m`` each;
* ``hump``: a round-top hump 3.7 m long (the TRL "standard" profile, road_profile.events),
  50, 75 and 100 mm high, at 20, 30 and 40 km/h, 40 m into an 80 m class B road;
* ``hump-worn``: the same on a worn seat (k1 and c1 at 80 % of Table 1, as the study's wear
  sweep: every controller still designed on the new seat), where the end stop is reached.

Controllers: any of :data:`COMPARE_CONTROLLERS`. ``lqg`` is the LQG on measurable outputs
with its Kalman filter on the seat kit's noisy sensors (``lqg-rel`` of
:mod:`seat_study.estimation`); the others get the true state.

Per run (:data:`COMPARE_KEYS`): a_w and its Table 4 label, the ISO 2631-1 check of the
basic method (crest factor, MTVV and VDV ratios), the peak stroke, the end-stop hits (entries
into |z1 - z2| >= 50 mm) and the time beyond it, the peak |u| and the share of steps
saturated, the tyre-load minimum and the time off the road (total tyre force <= 0, where the
linear tyre model no longer holds); on humps also the shock metrics of the event window (from
the wheel reaching the hump to 2 s after it left it).

No ROS. Outputs (:func:`write_compare`): compare.csv, compare.json, compare.md and figures.
"""
from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from seat_control.comfort.metrics import basic_method_check, evaluate
from seat_control.comfort.shock import shock_metrics
from seat_control.controllers import CONTROLLERS
from seat_sim.tyre import time_off_road, total_tyre_force_n

from .compare_drives import (HUMP_HEIGHTS_M, HUMP_SPEEDS_KMH, STROKE_LIMIT_M, WORN_FACTOR,
                             CompareScenario, compare_scenarios, controllers_of, drive)
from .compare_figures import write_compare_figures
from .controller_list import parse_controller_list
from .errors import StudyError

__all__ = ["COMPARE_CONTROLLERS", "COMPARE_KEYS", "CompareScenario", "compare_scenarios",
           "run_compare", "write_compare", "parse_controllers", "HUMP_HEIGHTS_M",
           "HUMP_SPEEDS_KMH", "WORN_FACTOR"]

#: Controllers ``--compare`` accepts: every one of the table (``lqg`` with its filter).
COMPARE_CONTROLLERS = CONTROLLERS
#: The default list, in table order.
DEFAULT_COMPARE = ("passive", "skyhook", "pid", "lqr", "mpc", "lqg")
#: |u| at or above this counts as saturated.
_SATURATED = 1.0 - 1e-9
COMPARE_KEYS = ("set", "road_class", "speed_kmh", "hump_height_m", "seed", "controller",
                "aw_rms", "comfort", "crest_factor", "mtvv_ratio", "vdv_ratio",
                "basic_method_sufficient", "peak_stroke_m", "end_stop_hits",
                "end_stop_time_s", "u_max_abs", "saturated_share", "tyre_force_min_n",
                "tyre_off_road_s", "tyre_off_road_fraction", "event_peak_accel_m_s2", "event_vdv_m_s175", "event_peak_stroke_m")


def parse_controllers(text: str) -> tuple[str, ...]:
    """``"passive,lqr,mpc"`` -> a tuple; a one-line StudyError names an unknown one."""
    return parse_controller_list(text, "--compare", COMPARE_CONTROLLERS, DEFAULT_COMPARE)


def _hits(stroke: np.ndarray, limit: float) -> tuple[int, float, float]:
    """(entries into |stroke| >= limit, samples there, peak |stroke|)."""
    beyond = np.abs(stroke) >= limit
    entries = int(np.count_nonzero(beyond[1:] & ~beyond[:-1]) + (1 if beyond[0] else 0))
    return entries, int(np.count_nonzero(beyond)), float(np.max(np.abs(stroke)))


def run_one(cs: CompareScenario, controller: str) -> dict:
    """One row of :data:`COMPARE_KEYS` for drive ``cs`` under ``controller``."""
    x, u, acc, zeta, plant = drive(cs, controller)
    dt = 1e-3
    fs = 1.0 / dt
    m = evaluate(acc, fs)
    check = basic_method_check(m)
    stroke = x[:, 0] - x[:, 2]
    hits, n_beyond, peak = _hits(stroke, STROKE_LIMIT_M)
    tyre = total_tyre_force_n(x, zeta, plant)
    off_s, off_share = time_off_road(tyre, dt)
    row = {
        "set": cs.kind, "road_class": cs.road_class, "speed_kmh": cs.speed_kmh,
        "hump_height_m": cs.hump_height_m, "seed": cs.seed, "controller": controller,
        "aw_rms": float(m.aw_rms), "comfort": " / ".join(m.comfort),
        "crest_factor": float(check.crest_factor), "mtvv_ratio": float(check.mtvv_ratio),
        "vdv_ratio": float(check.vdv_ratio), "basic_method_sufficient": bool(check.sufficient),
        "peak_stroke_m": peak, "end_stop_hits": hits, "end_stop_time_s": n_beyond * dt,
        "u_max_abs": float(np.max(np.abs(u))),
        "saturated_share": float(np.mean(np.abs(u) >= _SATURATED)),
        "tyre_force_min_n": float(np.min(tyre)),
        "tyre_off_road_s": off_s, "tyre_off_road_fraction": off_share,
        "event_peak_accel_m_s2": None, "event_vdv_m_s175": None, "event_peak_stroke_m": None,
    }
    win = cs.event_window_s()
    if win is not None:
        ev = shock_metrics(acc, stroke, fs, [win], stroke_limit_m=STROKE_LIMIT_M)[0]
        row.update(event_peak_accel_m_s2=float(ev.peak_accel_m_s2),
                   event_vdv_m_s175=float(ev.vdv_m_s175),
                   event_peak_stroke_m=float(ev.peak_stroke_m))
    return row


def run_compare(controllers: Sequence[str] = DEFAULT_COMPARE, seeds: Sequence[int] = (0,),
                distance_m: float = 250.0, sets: Sequence[str] = ("random", "hump", "hump-worn"),
                progress: Callable[[int, int, str], None] | None = None) -> list[dict]:
    """Every (drive, controller); one row each (:data:`COMPARE_KEYS`)."""
    for c in controllers:
        parse_controllers(c)
    if not (isinstance(distance_m, (int, float)) and math.isfinite(distance_m)
            and distance_m > 0):
        raise StudyError(f"--distance must be > 0 m, got {distance_m!r}")
    drives = compare_scenarios(seeds, distance_m, sets)
    total = len(drives) * len(controllers)
    rows = []
    for cs in drives:
        for c in controllers:
            rows.append(run_one(cs, c))
            if progress:
                what = (f"{cs.kind} {cs.hump_height_m * 1e3:.0f} mm" if cs.hump_height_m
                        else f"class {cs.road_class}")
                progress(len(rows), total, f"{what} {cs.speed_kmh:g} km/h {c}")
    return rows


# ------------------------------------------------------------------ outputs
def write_compare(rows: list[dict], out: Path, figures: bool = True) -> list[Path]:
    """compare.csv, compare.json, compare.md (and figures) in ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "compare.csv", out / "compare.json", out / "compare.md"]
    with open(paths[0], "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COMPARE_KEYS)
        w.writeheader()
        w.writerows(rows)
    paths[1].write_text(json.dumps(rows, indent=1))
    paths[2].write_text(compare_markdown(rows))
    if figures:
        paths += write_compare_figures(rows, out)
    return paths


def _mean(rows, key) -> float:
    v = [r[key] for r in rows if r[key] is not None]
    return float(np.mean(v)) if v else float("nan")


def compare_markdown(rows: list[dict]) -> str:
    """The comparison as Markdown: a_w per random-road scenario, and the hump tables."""
    ctrls = controllers_of(rows)
    lines = ["# Controller comparison", ""]
    rnd = [r for r in rows if r["set"] == "random"]
    if rnd:
        lines += ["## Random roads (the paper's 14 scenarios): a_w [m/s²] and label", "",
                  "| class | km/h | " + " | ".join(ctrls) + " |",
                  "|---|---|" + "---|" * len(ctrls)]
        keys = sorted({(r["road_class"], r["speed_kmh"]) for r in rnd})
        for cls, v in keys:
            cells = []
            for c in ctrls:
                sel = [r for r in rnd if (r["road_class"], r["speed_kmh"], r["controller"])
                       == (cls, v, c)]
                cells.append(f"{_mean(sel, 'aw_rms'):.3f} ({sel[0]['comfort']})" if sel else "-")
            lines.append(f"| {cls} | {v:g} | " + " | ".join(cells) + " |")
        lines += ["", "| mean over the scenarios | | " + " | ".join(
            f"{_mean([r for r in rnd if r['controller'] == c], 'aw_rms'):.3f}" for c in ctrls)
            + " |", ""]
        lines += _limits_table(rnd, ctrls, "Random roads: the limits")
        lines += _tyre_table(rnd, ctrls, "Random roads: tyre load")
    for kind, title in (("hump", "Humps (class B road, new seat)"),
                        ("hump-worn", f"Humps on a worn seat (k1, c1 at {WORN_FACTOR:.0%})")):
        hm = [r for r in rows if r["set"] == kind]
        if not hm:
            continue
        lines += [f"## {title}: peak stroke [mm] (end-stop hits), event VDV [m/s^1.75]", "",
                  "| height mm | km/h | " + " | ".join(ctrls) + " |",
                  "|---|---|" + "---|" * len(ctrls)]
        for h, v in sorted({(r["hump_height_m"], r["speed_kmh"]) for r in hm}):
            cells = []
            for c in ctrls:
                sel = [r for r in hm if (r["hump_height_m"], r["speed_kmh"], r["controller"])
                       == (h, v, c)]
                if not sel:
                    cells.append("-")
                    continue
                r = sel[0]
                cells.append(f"{r['peak_stroke_m'] * 1e3:.1f} ({r['end_stop_hits']}), "
                             f"{r['event_vdv_m_s175']:.2f}")
            lines.append(f"| {h * 1e3:.0f} | {v:g} | " + " | ".join(cells) + " |")
        lines.append("")
        lines += _limits_table(hm, ctrls, f"{title}: the limits")
        lines += _tyre_table(hm, ctrls, f"{title}: tyre load")
    return "\n".join(lines) + "\n"


def _limits_table(rows, ctrls, title) -> list[str]:
    out = [f"### {title}", "",
           "| controller | a_w mean | peak stroke max [mm] | end-stop hits | peak abs(u) max "
           "| saturated [% of steps] | tyre load min [kN] | off the road [ms] (drives) "
           "| basic method enough |",
           "|---|---|---|---|---|---|---|---|---|"]
    for c in ctrls:
        sel = [r for r in rows if r["controller"] == c]
        ok = sum(r["basic_method_sufficient"] for r in sel)
        out.append(f"| {c} | {_mean(sel, 'aw_rms'):.3f} | "
                   f"{max(r['peak_stroke_m'] for r in sel) * 1e3:.1f} | "
                   f"{sum(r['end_stop_hits'] for r in sel)} | "
                   f"{max(r['u_max_abs'] for r in sel):.2f} | "
                   f"{100 * _mean(sel, 'saturated_share'):.2f} | "
                   f"{min(r['tyre_force_min_n'] for r in sel) / 1e3:.2f} | "
                   f"{1e3 * sum(r['tyre_off_road_s'] for r in sel):.0f} "
                   f"({sum(r['tyre_off_road_s'] > 0 for r in sel)}/{len(sel)}) | "
                   f"{ok}/{len(sel)} |")
    return out + [""]


def _tyre_table(rows, ctrls, title) -> list[str]:
    """Per drive and controller: the tyre load minimum [kN] and the time off the road [ms]
    (total tyre force <= 0; its share of the drive)."""
    hump = any(r["hump_height_m"] is not None for r in rows)
    out = [f"### {title}: minimum [kN] / time off the road [ms] (% of the drive)", "",
           ("| height mm " if hump else "| class ") + "| km/h | seed | " + " | ".join(ctrls)
           + " |", "|---|---|---|" + "---|" * len(ctrls)]
    keys = sorted({(r["hump_height_m"] if hump else r["road_class"], r["speed_kmh"], r["seed"])
                   for r in rows})
    for key in keys:
        cells = []
        for c in ctrls:
            sel = [r for r in rows if ((r["hump_height_m"] if hump else r["road_class"]),
                                       r["speed_kmh"], r["seed"], r["controller"]) == (*key, c)]
            cells.append(f"{sel[0]['tyre_force_min_n'] / 1e3:.1f} / "
                         f"{sel[0]['tyre_off_road_s'] * 1e3:.0f} "
                         f"({100 * sel[0]['tyre_off_road_fraction']:.2f} %)" if sel else "-")
        first = f"{key[0] * 1e3:.0f}" if hump else key[0]
        out.append(f"| {first} | {key[1]:g} | {key[2]} | " + " | ".join(cells) + " |")
    return out + [""]

"""What a Monte Carlo run says: the distribution of a_w per controller, and its files.

Statistics (:func:`summarize`, one row of :data:`SUMMARY_KEYS` per controller, over the
scenarios that ran):

- a_w [m/s²]: mean, standard deviation (ddof 1), 5th/50th/95th percentile (numpy's linear
  interpolation) and maximum;
- ``best``: in how many scenarios the controller has the lowest a_w of those run (the first
  named wins a tie);
- with ``passive`` among the controllers, the reduction of a_w against it in the same
  scenario, ``1 - a_w / a_w(passive)`` [-]: mean, 5th/50th/95th percentile and minimum (the
  worst case);
- the limits: the largest peak stroke [m], the share of scenarios with an end-stop hit, the
  mean share of saturated steps, the 95th percentile of VDV [m/s^1.75].

Files (:func:`write_monte_carlo`): ``montecarlo.csv`` (one row per scenario and controller,
every drawn value on each), ``montecarlo.json`` (settings, summary, the per-class and
sensitivity tables, every scenario), ``montecarlo.md`` and the figures
(:mod:`.montecarlo_figures`).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from .montecarlo import PARAMETERS
from .montecarlo_job import METRIC_KEYS
from .montecarlo_run import McResult

__all__ = ["SUMMARY_KEYS", "DRAW_KEYS", "PARAMETERS", "aw_matrix", "summarize", "by_class",
           "sensitivity", "write_monte_carlo", "monte_carlo_markdown", "console_summary"]

SUMMARY_KEYS = ("controller", "n", "aw_mean", "aw_std", "aw_p5", "aw_p50", "aw_p95", "aw_max",
                "best", "reduction_mean", "reduction_p5", "reduction_p50", "reduction_p95",
                "reduction_min", "peak_stroke_max_m", "end_stop_share",
                "saturated_share_mean", "vdv_p95")
#: The drawn values on every row of montecarlo.csv.
DRAW_KEYS = ("scenario", "index", "road_class", "speed_kmh", "driver_mass_kg", "k1_factor",
             "c1_factor", "road_seed", "m1_kg", "k1_n_m", "c1_n_s_m")
#: The drawn values whose effect :func:`sensitivity` measures, with their labels.
CSV_KEYS = DRAW_KEYS + ("controller",) + METRIC_KEYS + ("aw_reduction_vs_passive",)


def aw_matrix(rows: list[dict], controllers) -> np.ndarray:
    """a_w [m/s²] as an (n scenarios, n controllers) array."""
    return np.array([[r["results"][c]["aw_rms"] for c in controllers] for r in rows],
                    dtype=float).reshape(len(rows), len(controllers))


def _metric(rows, c, key) -> np.ndarray:
    return np.array([r["results"][c][key] for r in rows], dtype=float)


def summarize(rows: list[dict], controllers) -> list[dict]:
    """One row of :data:`SUMMARY_KEYS` per controller (module docstring)."""
    controllers = list(controllers)
    aw = aw_matrix(rows, controllers)
    n = aw.shape[0]
    best = (np.bincount(np.argmin(aw, axis=1), minlength=len(controllers)) if n
            else np.zeros(len(controllers), int))
    ref = aw[:, controllers.index("passive")] if "passive" in controllers else None
    out = []
    for j, c in enumerate(controllers):
        a = aw[:, j]
        s = {"controller": c, "n": n, "best": int(best[j])}
        if n:
            p5, p50, p95 = np.percentile(a, [5, 50, 95])
            s.update(aw_mean=float(np.mean(a)), aw_std=float(np.std(a, ddof=1)) if n > 1
                     else 0.0, aw_p5=float(p5), aw_p50=float(p50), aw_p95=float(p95),
                     aw_max=float(np.max(a)),
                     peak_stroke_max_m=float(np.max(_metric(rows, c, "peak_stroke_m"))),
                     end_stop_share=float(np.mean(_metric(rows, c, "end_stop_hits") > 0)),
                     saturated_share_mean=float(np.mean(_metric(rows, c, "saturated_share"))),
                     vdv_p95=float(np.percentile(_metric(rows, c, "vdv_m_s175"), 95)))
        red = {}
        if n and ref is not None and c != "passive":
            d = 1.0 - a / ref
            q5, q50, q95 = np.percentile(d, [5, 50, 95])
            red = dict(reduction_mean=float(np.mean(d)), reduction_p5=float(q5),
                       reduction_p50=float(q50), reduction_p95=float(q95),
                       reduction_min=float(np.min(d)))
        out.append({k: s.get(k, red.get(k)) for k in SUMMARY_KEYS})
    return out


def by_class(rows: list[dict], controllers) -> list[dict]:
    """Per road class: the number of scenarios and the median a_w [m/s²] per controller."""
    out = []
    for cls in sorted({r["road_class"] for r in rows}):
        sel = [r for r in rows if r["road_class"] == cls]
        out.append({"road_class": cls, "n": len(sel),
                    "aw_p50": {c: float(np.median(_metric(sel, c, "aw_rms")))
                               for c in controllers}})
    return out


def sensitivity(rows: list[dict], controllers) -> list[dict]:
    """Spearman's rank correlation of each active controller's a_w / a_w(passive) with each
    drawn value (:data:`PARAMETERS`): which of them the design is not robust to. The ratio
    takes the road's roughness out (the loop is linear until it saturates). Empty without
    ``passive``; None where a value was held fixed or fewer than 3 scenarios ran."""
    if "passive" not in controllers or len(rows) < 3:
        return []
    from scipy.stats import spearmanr
    ref = _metric(rows, "passive", "aw_rms")
    out = []
    for c in controllers:
        if c == "passive":
            continue
        ratio = _metric(rows, c, "aw_rms") / ref
        row = {"controller": c}
        for key, _label in PARAMETERS:
            v = np.array([r[key] for r in rows], dtype=float)
            row[key] = (None if np.ptp(v) == 0 or np.ptp(ratio) == 0
                        else float(spearmanr(v, ratio).statistic))
        out.append(row)
    return out


# ------------------------------------------------------------------ files
def _csv_rows(rows: list[dict], controllers) -> list[dict]:
    out = []
    for r in rows:
        ref = r["results"]["passive"]["aw_rms"] if "passive" in controllers else None
        for c in controllers:
            m = r["results"][c]
            red = None if ref is None or c == "passive" else 1.0 - m["aw_rms"] / ref
            out.append({**{k: r[k] for k in DRAW_KEYS}, "controller": c,
                        **{k: m[k] for k in METRIC_KEYS}, "aw_reduction_vs_passive": red})
    return out


def write_monte_carlo(res: McResult, out: Path, figures: bool = True) -> list[Path]:
    """montecarlo.csv, .json, .md (and the figures) in ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    rows, ctrls = res.rows, list(res.controllers)
    paths = [out / "montecarlo.csv", out / "montecarlo.json", out / "montecarlo.md"]
    with open(paths[0], "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_KEYS)
        w.writeheader()
        w.writerows(_csv_rows(rows, ctrls))
    doc = {"config": res.config(), "summary": summarize(rows, ctrls),
           "by_class": by_class(rows, ctrls), "sensitivity": sensitivity(rows, ctrls),
           "failures": [{"scenario": s, "error": e} for s, e in res.failures],
           "scenarios": rows}
    paths[1].write_text(json.dumps(doc, indent=1))
    paths[2].write_text(monte_carlo_markdown(res))
    if figures and rows:
        from .montecarlo_figures import write_monte_carlo_figures
        paths += write_monte_carlo_figures(rows, ctrls, out)
    return paths


def _f(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _summary_table(summary: list[dict], has_passive: bool) -> list[str]:
    head = ["controller", "a_w mean", "std", "p5", "p50", "p95", "max", "best"]
    if has_passive:
        head += ["reduction p5", "p50", "p95", "worst"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary:
        cells = [s["controller"]] + [_f(s[k], ".3f") for k in
                                     ("aw_mean", "aw_std", "aw_p5", "aw_p50", "aw_p95",
                                      "aw_max")] + [f"{s['best']}/{s['n']}"]
        if has_passive:
            cells += [_f(None if s[k] is None else 100 * s[k], ".1f") + ("" if s[k] is None
                                                                        else " %")
                      for k in ("reduction_p5", "reduction_p50", "reduction_p95",
                                "reduction_min")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def monte_carlo_markdown(res: McResult) -> str:
    """The run as Markdown: settings, the a_w distribution, limits, per class, sensitivity."""
    rows, ctrls = res.rows, list(res.controllers)
    cfg = res.config()
    rg = res.ranges
    length = (f"{res.duration_s:g} s" if res.duration_s is not None
              else f"{res.distance_m:g} m")
    speeds = ", ".join(f"{c} {lo:g}-{hi:g}" for c, (lo, hi) in
                       ((c, rg.speed_range_kmh(c)) for c in rg.classes))
    lines = ["# Monte Carlo study", "",
             f"{cfg['n']} scenarios (seed {res.seed}), each driven {length} under "
             f"{', '.join(ctrls)}; every controller designed on Table 1 and driving the drawn "
             f"plant. Backend: {res.backend}.", "",
             "Drawn uniformly: road class " + ", ".join(rg.classes)
             + f"; speed [km/h] {speeds}; driver mass {rg.driver_mass_kg[0]:g}-"
             f"{rg.driver_mass_kg[1]:g} kg (+ 20 kg seat); k1 and c1 each at "
             f"{rg.wear[0]:g}-{rg.wear[1]:g} of Table 1; a road seed.", ""]
    if res.failures:
        lines += [f"**{len(res.failures)} scenario(s) failed** and are left out: "
                  + "; ".join(f"{s}: {e}" for s, e in res.failures), ""]
    if not rows:
        return "\n".join(lines) + "\n"
    summary = summarize(rows, ctrls)
    has_p = "passive" in ctrls
    lines += ["## a_w [m/s²] per controller", "",
              "`best`: scenarios where it has the lowest a_w. "
              + ("Reduction: 1 - a_w / a_w(passive) in the same scenario; worst = the "
                 "smallest." if has_p else ""), ""]
    lines += _summary_table(summary, has_p) + [""]
    lines += ["## Limits", "",
              "| controller | peak stroke max [mm] | scenarios with an end-stop hit | "
              "saturated steps (mean) | VDV p95 [m/s^1.75] |", "|---|---|---|---|---|"]
    for s in summary:
        lines.append(f"| {s['controller']} | {s['peak_stroke_max_m'] * 1e3:.1f} | "
                     f"{100 * s['end_stop_share']:.1f} % | "
                     f"{100 * s['saturated_share_mean']:.2f} % | {s['vdv_p95']:.2f} |")
    lines += ["", "## Median a_w [m/s²] per road class", "",
              "| class | scenarios | " + " | ".join(ctrls) + " |",
              "|---|---|" + "---|" * len(ctrls)]
    for b in by_class(rows, ctrls):
        lines.append(f"| {b['road_class']} | {b['n']} | "
                     + " | ".join(f"{b['aw_p50'][c]:.3f}" for c in ctrls) + " |")
    sens = sensitivity(rows, ctrls)
    if sens:
        lines += ["", "## What the reduction depends on", "",
                  "Spearman's rank correlation of a_w / a_w(passive) with each drawn value "
                  "(+1: the ratio grows with it, i.e. the controller gains less; 0: no "
                  "monotonic effect).", "",
                  "| controller | " + " | ".join(lab for _k, lab in PARAMETERS) + " |",
                  "|---|" + "---|" * len(PARAMETERS)]
        for s in sens:
            lines.append(f"| {s['controller']} | "
                         + " | ".join(_f(s[k], "+.2f") for k, _l in PARAMETERS) + " |")
    lines += ["", "![a_w distribution](mc_aw.png)", "",
              "![a_w against the drawn values](mc_params.png)", ""]
    return "\n".join(lines) + "\n"


def console_summary(res: McResult) -> str:
    """The summary table for the terminal (plain text)."""
    rows, ctrls = res.rows, list(res.controllers)
    if not rows:
        return "no scenario ran"
    summary = summarize(rows, ctrls)
    has_p = "passive" in ctrls
    head = f"{'controller':<10} {'a_w mean':>8} {'p5':>7} {'p50':>7} {'p95':>7} {'max':>7} " \
           f"{'best':>7}" + (f" {'reduction p5/p50/worst':>24}" if has_p else "")
    out = [f"a_w [m/s^2] over {len(rows)} scenarios", head]
    for s in summary:
        line = (f"{s['controller']:<10} {s['aw_mean']:8.3f} {s['aw_p5']:7.3f} "
                f"{s['aw_p50']:7.3f} {s['aw_p95']:7.3f} {s['aw_max']:7.3f} "
                f"{s['best']:>3}/{s['n']:<3}")
        if has_p and s["reduction_p50"] is not None:
            line += (f" {100 * s['reduction_p5']:6.1f}/{100 * s['reduction_p50']:.1f}/"
                     f"{100 * s['reduction_min']:.1f} %").rjust(25)
        out.append(line)
    return "\n".join(out)

"""The study's tables: results.json, results.csv and summary.md."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from .engine import RESULT_KEYS
from .runner import StudyResult

__all__ = ["write_tables"]


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_tables(res: StudyResult, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    agg = res.aggregate()
    doc = {"runs": [{k: _clean(r[k]) for k in RESULT_KEYS} for r in res.runs],
           "aggregate": agg, "wear_sweep": res.wear, "mass_sweep": res.mass,
           "config": {"classes": list(res.config.classes), "seeds": list(res.config.seeds),
                      "distance_m": res.config.distance_m, "controller": res.config.controller,
                      "dt_s": 1e-3}}
    pj = out / "results.json"
    pj.write_text(json.dumps(doc, indent=1, default=_clean))
    pc = out / "results.csv"
    with pc.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(RESULT_KEYS)
        for r in res.runs:
            w.writerow([";".join(r[k]) if k == "comfort" else r[k] for k in RESULT_KEYS])
    pm = out / "summary.md"
    pm.write_text(_markdown(res, agg))
    return [pj, pc, pm]


def _off_road(a: dict, n_seeds: int) -> str:
    """"33 (0.37 %)" ms off the road of an aggregate row (with seeds: the longest, k/n)."""
    text = f"{a['tyre_off_road_s_max'] * 1e3:.0f} ({100 * a['tyre_off_road_fraction_max']:.2f} %)"
    return text + (f", {a['seeds_off_road']}/{n_seeds} seeds" if n_seeds > 1 else "")


def _markdown(res: StudyResult, agg: list[dict]) -> str:
    n = len(res.config.seeds)
    lines = [
        "# Offline study: passive vs active seat (paper section 3)",
        "",
        f"Distance {res.config.distance_m:g} m per run, seeds {list(res.config.seeds)}, "
        f"active controller `{res.config.controller}`, 1 kHz ZOH plant. a_w is the ISO 2631-1 "
        "Wk-weighted RMS of the seat acceleration (eq. 25)" + (
            "; mean ± 1 s.d. over seeds." if n > 1 else ".") + " Off the road: the time "
        "with the total tyre force Z = Z_st + Z_dyn <= 0, where the linear tyre model no "
        "longer holds (docs/fidelity.md)" + ("; the longest of the seeds, and how many seeds "
                                             "left the road." if n > 1 else "."),
        "",
        "| class | speed km/h | passive a_w m/s² | active a_w m/s² | reduction | passive comfort "
        "| active comfort | max abs u | max abs Fa N | min tyre force kN | off the road ms (% "
        "of the drive), passive / active |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    key = {(a["road_class"], a["speed_kmh"], a["suspension"]): a for a in agg}
    from seat_control.comfort.bands import classify
    for (c, v, s) in sorted(k for k in key if k[2] == "passive"):
        p, a = key[(c, v, "passive")], key.get((c, v, "active"))
        if a is None:
            continue

        def fmt(x):
            return f"{x['aw_rms_mean']:.3f}" + (f" ± {x['aw_rms_std']:.3f}" if n > 1 else "")
        red = 100 * (1 - a["aw_rms_mean"] / p["aw_rms_mean"])
        lines.append(
            f"| {c} | {v:g} | {fmt(p)} | {fmt(a)} | {red:.0f} % | "
            f"{', '.join(classify(p['aw_rms_mean']))} | {', '.join(classify(a['aw_rms_mean']))} "
            f"| {a['u_max_abs_max']:.2f} | {a['fa_max_abs_max']:.0f} | "
            f"{min(p['tyre_force_min'], a['tyre_force_min']) / 1e3:.1f} | "
            f"{_off_road(p, n)} / {_off_road(a, n)} |")
    for title, rows, key_name, unit in (("Seat wear (Fig. 13)", res.wear, "wear_factor", "%"),
                                        ("Driver mass (Fig. 14)", res.mass, "driver_mass_kg",
                                         "kg")):
        if not rows:
            continue
        lines += ["", f"## {title}", "", f"| class | speed | {key_name} | passive a_w | "
                  "active a_w |", "|---|---|---|---|---|"]
        groups = sorted({(r["road_class"], r["speed_kmh"], r[key_name]) for r in rows})
        for c, v, x in groups:
            def mean(s):
                vals = [r["aw_rms"] for r in rows if (r["road_class"], r["speed_kmh"],
                                                      r[key_name], r["suspension"]) == (c, v, x, s)]
                return sum(vals) / len(vals)
            xs = f"{100 * x:.0f} %" if unit == "%" else f"{x:g} kg"
            lines.append(f"| {c} | {v:g} | {xs} | {mean('passive'):.3f} | {mean('active'):.3f} |")
    lines.append("")
    return "\n".join(lines)

"""Write a fleet result (:func:`.fleet.analyze_fleet`): JSON, CSV, Markdown, a figure.

Files in the output directory:

* ``fleet.json``: every number (the result dict as it is);
* ``fleet_runs.csv``: one row per run (failed runs too, with their error), full precision;
* ``fleet_groups.csv``: one row per group, its daily exposure, full precision;
* ``fleet_report.md``: both tables, rounded, and the failed runs;
* ``fleet_exposure.png``: A(8) and daily VDV per group against the action and limit
  values (unless ``figures=False``).
"""
from __future__ import annotations

import csv
import datetime as _dt
import json
from pathlib import Path

__all__ = ["write_fleet", "RUN_COLUMNS", "GROUP_COLUMNS", "hours"]

#: (column, key in a run row) of ``fleet_runs.csv``, after ``run``, ``status`` and the keys.
RUN_COLUMNS = (
    ("start_utc", None), ("duration_s", "duration_s"), ("n_samples", "n_samples"),
    ("fs_hz", "fs_hz"), ("missing_samples", "missing_samples"),
    ("aw_rms_m_s2", "aw_rms"), ("vdv_m_s175", "vdv"), ("mtvv_m_s2", "mtvv"),
    ("crest_factor", "crest_factor"), ("partial_a8_m_s2", "partial_a8_m_s2"),
    ("aw_rms_monitor_m_s2", "aw_rms_monitor"), ("agrees", "agrees"),
    ("namespace", "namespace"), ("path", "path"),
)
#: (column, key in a group dict) of ``fleet_groups.csv``, after the keys.
GROUP_COLUMNS = (
    ("runs", "runs"), ("exposure_s", "exposure_s"), ("aw_eq_m_s2", "aw_eq_m_s2"),
    ("a8_m_s2", "a8_m_s2"), ("a8_action_reached", "a8_action_reached"),
    ("a8_limit_reached", "a8_limit_reached"), ("time_to_a8_action_s", "time_to_a8_action_s"),
    ("time_to_a8_limit_s", "time_to_a8_limit_s"), ("vdv_m_s175", "vdv_m_s175"),
    ("vdv_action_reached", "vdv_action_reached"), ("vdv_limit_reached", "vdv_limit_reached"),
    ("time_to_vdv_action_s", "time_to_vdv_action_s"),
    ("time_to_vdv_limit_s", "time_to_vdv_limit_s"), ("missing_samples", "missing_samples"),
    ("notes", "notes"),
)


def _utc(ns: int | None) -> str:
    if ns is None:
        return ""
    t = _dt.datetime.fromtimestamp(ns / 1e9, tz=_dt.timezone.utc)
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        return "; ".join(map(str, v))
    return str(v)


def hours(seconds: float | None) -> str:
    """A time in hours for people: ``12.3 h``, ``never`` for None (zero vibration)."""
    if seconds is None:
        return "never"
    h = seconds / 3600.0
    return f"{h:.3g} h" if h < 1000 else f"{h:.0f} h"


def _write_csv(path: Path, header: list[str], rows: list[list]) -> Path:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([_cell(v) for v in r])
    return path


def _runs_csv(doc: dict, out: Path) -> Path:
    keys = doc["group_by"]
    header = ["run", "status", *keys, *(c for c, _k in RUN_COLUMNS), "error"]
    rows = []
    for r in doc["runs"]:
        vals = [_utc(r["start_ns"]) if k is None else r.get(k) for _c, k in RUN_COLUMNS]
        rows.append([r["run"], "ok", *(r["group"][k] for k in keys), *vals, None])
    for f in doc["failed"]:
        rows.append([f["run"], "failed", *([None] * len(keys)),
                     *([None] * (len(RUN_COLUMNS) - 1)), f["path"], f["error"]])
    return _write_csv(out / "fleet_runs.csv", header, rows)


def _groups_csv(doc: dict, out: Path) -> Path:
    keys = doc["group_by"]
    header = [*keys, *(c for c, _k in GROUP_COLUMNS)]
    rows = [[*(g["key"][k] for k in keys), *(g.get(k) for _c, k in GROUP_COLUMNS)]
            for g in doc["groups"]]
    return _write_csv(out / "fleet_groups.csv", header, rows)


def _yn(v) -> str:
    return "–" if v is None else ("**yes**" if v else "no")


def _f(v, fmt: str = ".4g") -> str:
    return "–" if v is None else format(v, fmt)


def _markdown(doc: dict, figure: str | None) -> str:
    keys = doc["group_by"]
    c = doc["counts"]
    m = doc["method"]
    lines = [
        "# Fleet analysis", "",
        f"{c['found']} runs found, {c['analysed']} analysed ({c['cached']} from the cache, "
        f"{c['read']} read), {c['failed']} failed; {doc['drive_s'] / 3600:.3g} h of drive. "
        f"Grouped by {', '.join(keys)} (day in {m['time_zone']}). Created "
        f"{doc['created_utc']}, backend {doc['backend']}.", "",
        "Daily exposure per Directive 2002/44/EC: A(8) action value "
        f"{m['a8_action_m_s2']} m/s², limit {m['a8_limit_m_s2']} m/s²; VDV action "
        f"{m['vdv_action_m_s175']} m/s^1.75, limit {m['vdv_limit_m_s175']} m/s^1.75. "
        "\"Reached after\" is the total exposure time of the day at which the value would be "
        "reached if the same vibration went on.", "",
        "## Groups", "",
        "| " + " | ".join(keys) + " | runs | exposure | A(8) [m/s²] | action | limit | "
        "action reached after | VDV [m/s^1.75] | action | limit | action reached after |",
        "|" + "---|" * (len(keys) + 10),
    ]
    for g in doc["groups"]:
        lines.append(
            "| " + " | ".join(g["key"][k] for k in keys) +
            f" | {g['runs']} | {hours(g['exposure_s'])} | {_f(g['a8_m_s2'])} | "
            f"{_yn(g['a8_action_reached'])} | {_yn(g['a8_limit_reached'])} | "
            f"{hours(g['time_to_a8_action_s'])} | {_f(g['vdv_m_s175'])} | "
            f"{_yn(g['vdv_action_reached'])} | {_yn(g['vdv_limit_reached'])} | "
            f"{hours(g['time_to_vdv_action_s'])} |")
    notes = [(g, n) for g in doc["groups"] for n in g["notes"]]
    if notes:
        lines += [""] + [f"- {', '.join(g['key'].values())}: {n}" for g, n in notes]
    if figure:
        lines += ["", f"![A(8) and daily VDV per group]({figure})"]
    lines += ["", "## Runs", "",
              "| run | " + " | ".join(keys) + " | start (UTC) | duration [s] | a_w RMS "
              "[m/s²] | VDV [m/s^1.75] | partial A(8) [m/s²] | missing | live a_w agrees |",
              "|" + "---|" * (len(keys) + 8)]
    for r in doc["runs"]:
        lines.append(
            f"| {r['run']} | " + " | ".join(r["group"][k] for k in keys) +
            f" | {_utc(r['start_ns'])[:19]} | {r['duration_s']:.1f} | {_f(r['aw_rms'])} | "
            f"{_f(r['vdv'])} | {_f(r['partial_a8_m_s2'])} | {r['missing_samples']} | "
            f"{_yn(r['agrees'])} |")
    if doc["failed"]:
        lines += ["", "## Failed runs (skipped)", ""]
        lines += [f"- `{f['run']}`: {f['error']}" for f in doc["failed"]]
    return "\n".join(lines) + "\n"


def _figure(doc: dict, out: Path) -> Path | None:
    groups = doc["groups"]
    if not groups:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    m = doc["method"]
    labels = [", ".join(g["key"].values()) for g in groups]
    x = range(len(groups))
    fig, axes = plt.subplots(1, 2, figsize=(max(6.0, 1.0 + 0.7 * len(groups)) * 2, 4.2))
    for ax, key, act, lim, unit, title in (
            (axes[0], "a8_m_s2", m["a8_action_m_s2"], m["a8_limit_m_s2"], "m/s²", "A(8)"),
            (axes[1], "vdv_m_s175", m["vdv_action_m_s175"], m["vdv_limit_m_s175"],
             "m/s^1.75", "daily VDV")):
        vals = [g[key] or 0.0 for g in groups]
        ax.bar(x, vals, color="tab:blue")
        ax.axhline(act, color="tab:orange", ls="--", label=f"action {act:g}")
        ax.axhline(lim, color="tab:red", ls="--", label=f"limit {lim:g}")
        ax.set_yscale("log")
        ax.set_ylim(min([v for v in vals if v > 0] + [act]) / 3, lim * 3)
        ax.set_xticks(list(x), labels, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(f"{title} [{unit}]")
        ax.set_title(f"{title} per group")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "fleet_exposure.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_fleet(doc: dict, out: str | Path, *, figures: bool = True) -> list[Path]:
    """Write the files of the module doc into ``out``; the paths written."""
    out = Path(out)
    files = []
    fig = _figure(doc, out) if figures else None
    p = out / "fleet.json"
    p.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
    files.append(p)
    files.append(_runs_csv(doc, out))
    files.append(_groups_csv(doc, out))
    md = out / "fleet_report.md"
    md.write_text(_markdown(doc, fig.name if fig else None))
    files.append(md)
    if fig:
        files.append(fig)
    return files

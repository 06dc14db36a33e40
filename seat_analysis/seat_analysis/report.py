"""``report.md``, ``report.html`` (figures embedded as base64) and ``summary.json``.

Both reports are rendered from the summary dict alone (:func:`.pipeline.analyze`), through one
list of blocks, so the Markdown, the HTML and the JSON always hold the same numbers.
"""
from __future__ import annotations

import base64
import html
import json
import math
import re
from pathlib import Path

__all__ = ["write_report", "blocks", "render_markdown", "render_html", "REPORT_FILES"]

REPORT_FILES = ("report.md", "report.html", "summary.json")


def _f(v, fmt: str = "{:.4g}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (list, tuple)):
        return ", ".join(str(x) for x in v) or "–"
    if isinstance(v, (int, float)):
        return fmt.format(v)
    return str(v)


def _pct(v) -> str:
    return "–" if v is None else f"{100 * v + 0.0:+.3f} %"


def _pcts(p: dict | None) -> list[str]:
    if not p or not p.get("n"):
        return ["–"] * 6
    return [_f(p.get(k), "{:.3f}") for k in ("p50", "p90", "p99", "p99.9", "max")] + \
        [str(p["n"])]


def _comfort_blocks(e: dict) -> list:
    c = e["comfort"]
    rows = []
    for key, name, unit in (("aw_rms", "a_w RMS", "m/s²"), ("mtvv", "MTVV", "m/s²"),
                            ("vdv", "VDV", "m/s^1.75"), ("crest_factor", "crest factor", "–")):
        rows.append([f"{name} [{unit}]", _f(c[key]), _f(c[f"{key}_monitor"]),
                     _pct(c["rel_diff"].get(key))])
    agree = c["agrees"]
    verdict = ("no live metrics to compare" if agree is None else
               f"recomputed and live agree within {100 * c['agrees_within']:g} %" if agree
               else f"recomputed and live DIFFER by more than {100 * c['agrees_within']:g} %")
    more = [
        ["comfort (Table 4)", _f(c["comfort"])],
        ["A(8) [m/s²]", f"{_f(c['a8'])} ({c['a8_status']}, {_f(c['exposure_h'], '{:g}')} h)"],
        ["daily VDV [m/s^1.75]", f"{_f(c['vdv_exposure'])} ({c['vdv_status']})"],
        ["peak a_w [m/s²]", _f(c["peak_m_s2"])],
        ["MTVV / a_w, VDV ratio", f"{_f(c['mtvv_ratio'])}, {_f(c['vdv_ratio'])}"],
        ["evaluated", f"{c['n_samples']} samples, {_f(c['duration_s'], '{:.3f}')} s at "
                      f"{_f(c['fs_hz'], '{:g}')} Hz ({c['fs_source']})"],
        ["gravity removed [m/s²]", f"{_f(c['gravity_removed_m_s2'], '{:g}')} (raw mean "
                                   f"{_f(c['accel_mean_raw_m_s2'], '{:.4f}')})"],
        ["a_w RMS, gaps interpolated [m/s²]", _f(c["aw_rms_gapfilled"])],
        ["samples dropped (non-finite, stamp not increasing)",
         f"{c['dropped_nonfinite']}, {c['dropped_backwards']}"],
        ["live monitor samples", _f(c["monitor_samples"], "{:d}")],
        ["live metrics from", _f(e.get("metrics_source"))],
    ]
    out = [("h", 3, "Comfort (ISO 2631-1), recomputed from the raw accelerometer"),
           ("table", ["metric", "recomputed", "live monitor (last value)", "difference"], rows),
           ("p", verdict + "."),
           ("table", ["", "value"], more)]
    if c["iso_notes"]:
        out.append(("ul", c["iso_notes"]))
    return out


def _timing_blocks(e: dict) -> list:
    t = e["timing"]
    st, cmd = t.get("state"), t.get("command")
    rows = [["state rate (stamps) [Hz]", _f(st and st["rate_hz"], "{:.2f}")],
            ["state rate (receive times) [Hz]", _f(st and st["rate_receive_hz"], "{:.2f}")],
            ["nominal rate [Hz]", _f(t["nominal_rate_hz"], "{:g}")],
            ["command rate [Hz]", _f(cmd and cmd["rate_hz"], "{:.2f}")],
            ["states answered", "–" if not cmd else
             f"{cmd['answered_states']} ({100 * cmd['answered_fraction']:.1f} %)"],
            ["commands matching no state", _f(cmd and cmd["unmatched_commands"], "{:d}")],
            ["duplicate answers", _f(cmd and cmd["duplicate_answers"], "{:d}")],
            ["recorder drops", _f(t.get("recorder_drops"))]]
    g = t["gaps"]
    rows += [[f"{t['gaps_source']} samples expected / received", f"{g['expected']} / "
              f"{g['received']}"],
             ["missing samples, gaps, longest gap [samples]",
              f"{g['missing']}, {g['gap_count']}, {g['longest_gap_samples']}"],
             ["duplicate / off-grid stamps", f"{g['duplicates']} / {g['off_grid']}"]]
    if g["gaps"]:
        rows.append(["first missing index ranges", ", ".join(
            f"{a}–{b}" if a != b else str(a) for a, b in g["gaps"][:10])])
    head = ["ms", "p50", "p90", "p99", "p99.9", "max", "n"]
    pr = []
    if st:
        pr.append(["period, state stamps"] + _pcts(st["period_stamp_ms"]))
        pr.append(["period, state receive times"] + _pcts(st["period_receive_ms"]))
        if st.get("period_send_ms"):
            pr.append(["period, state send times (plant)"] + _pcts(st["period_send_ms"]))
    if cmd:
        pr.append(["period, command receive times"] + _pcts(cmd["period_receive_ms"]))
    if t.get("latency_ms"):
        pr.append(["latency state → command (receive times)"] + _pcts(t["latency_ms"]))
    if t.get("latency_send_ms"):
        pr.append(["latency state → command (send times)"] + _pcts(t["latency_send_ms"]))
    out = [("h", 3, "Loop timing"), ("table", ["", "value"], rows)]
    if pr:
        out += [("table", head, pr),
                ("p", "Latency: " + t["latency_definition"] + ". The plant's own view is in "
                 "its counters below.")]
    ap = e.get("applied")
    if ap:
        rows = [[k, str(ap[k])] for k in ("steps", "fresh", "held", "passive", "refused",
                                          "conflict", "longest_non_fresh")]
        rows.append(["held fraction", _pct(ap["held_fraction"])])
        if ap.get("resim_max_rel_error") is not None:
            rows.append(["physics re-simulated from the record: max relative error",
                         f"{ap['resim_max_rel_error']:.1e} over "
                         f"{100 * ap['resim_coverage']:.1f} % of the steps"])
        elif ap.get("resim_note"):
            rows.append(["physics re-simulated from the record", ap["resim_note"]])
        out += [("p", "What the plant applied, step by step (its own record, /seat/applied; "
                 "the authority on held and passive steps, unlike the recorder's copy of the "
                 "commands):"), ("table", ["steps", "value"], rows)]
    plant = t.get("plant")
    if plant:
        out += [("p", f"Plant counters (its last /diagnostics: \"{plant.get('status')}\"):"),
                ("table", ["counter", "value"],
                 [[k, _f(v, "{:g}")] for k, v in plant.items() if k not in ("status", "level")])]
    ctrl = t.get("controller")
    if ctrl:
        out += [("p", f"Controller counters (last /diagnostics: \"{ctrl.get('status')}\"):"),
                ("table", ["counter", "value"],
                 [[k, _f(v, "{:g}")] for k, v in ctrl.items() if k not in ("status", "level")])]
    return out


def _signal_blocks(e: dict) -> list:
    s = e["signals"]
    rows = []
    for key, name, unit, scale in (
            ("seat_displacement_m", "seat displacement z1", "mm", 1e3),
            ("seat_velocity_m_s", "seat velocity ż1", "m/s", 1.0),
            ("suspension_stroke_m", "suspension stroke z1 − z2", "mm", 1e3),
            ("actuator_force_n", "actuator force Fa", "N", 1.0),
            ("command_u", "command u", "–", 1.0),
            ("tyre_force_dyn_n", "dynamic tyre force Z_dyn", "kN", 1e-3)):
        v = s.get(key)
        if v is None:
            rows.append([f"{name} [{unit}]", "–", "–", "–"])
        else:
            rows.append([f"{name} [{unit}]", _f(v["rms"] * scale), _f(v["max_abs"] * scale),
                         f"{_f(v['min'] * scale)} … {_f(v['max'] * scale)}"])
    out = [("h", 3, "Signals"), ("table", ["signal", "RMS", "max |·|", "range"], rows)]
    if s.get("lost_contact_samples") is not None:
        zmin = s.get("tyre_force_min_n")
        out.append(("p", f"Tyre force from {s['tyre_force_source']}; total Z = Z_st + Z_dyn "
                         f"(Z_st = {s['static_tyre_force_n']:.0f} N), minimum "
                         f"{_f(None if zmin is None else zmin / 1e3, '{:.1f}')} kN; samples "
                         f"with lost contact (Z ≤ 0, where the linear tyre model no longer "
                         f"holds): {s['lost_contact_samples']}, off the road "
                         f"{_off_road_ms(s)}."))
    return out


def _off_road_ms(d: dict) -> str:
    """"33 ms (0.37 %)": the time off the road of a bag's numbers, or "–"."""
    if d.get("tyre_off_road_s") is None:
        return "–"
    return (f"{d['tyre_off_road_s'] * 1e3:.0f} ms "
            f"({100 * d['tyre_off_road_fraction']:.2f} % of the samples)")


_FIG_TITLES = {
    "timeseries": "Seat acceleration (raw and weighted), displacement, velocity, command, force",
    "psd": "PSD of the raw and weighted acceleration (paper Fig. 7)",
    "running_rms": "Running RMS with the comfort bands of Table 4",
    "tyre_force": "Dynamic tyre force",
    "timing": "Histograms of the state → command latency and of the plant period",
    "compare_psd": "PSD of the raw and weighted acceleration, all bags (Fig. 7)",
    "compare_running_rms": "Running RMS, all bags",
    "compare_aw_rms": "a_w RMS per bag (Fig. 8 style)",
}


def blocks(doc: dict) -> list:
    """The report as a list of blocks: ("h", level, text), ("p", text), ("table", head, rows),
    ("ul", items), ("img", title, relative path)."""
    m = doc["method"]
    out: list = [
        ("h", 1, "Replay analysis"),
        ("p", f"`seatstack analyze`, {doc['created_utc']}, {len(doc['bags'])} bag(s). "
              f"ISO 2631-1 metrics are recomputed from the raw recorded accelerometer "
              f"({m['accelerometer']}) with g = {m['gravity_removed_m_s2']:g} m/s² "
              f"subtracted; weighting: {m['weighting']}. They are shown beside the last "
              "values the live comfort monitor published (/comfort/*); the two must agree "
              f"within {100 * m['agreement_tolerance']:g} %."),
    ]
    comp = doc.get("comparison")
    if comp:
        head = ["bag", "road", "speed km/h", "controller", "a_w RMS m/s²", "live a_w m/s²",
                "vs reference", "a_w gaps filled m/s²", "comfort", "MTVV", "VDV", "max |u|", "latency p99 ms",
                "missing samples", "min tyre force kN", "off the road ms"]
        rows = [[r["label"], _f(r["road_class"]), _f(r["speed_kmh"], "{:g}"),
                 _f(r["controller"]), _f(r["aw_rms"]), _f(r["aw_rms_monitor"]),
                 _pct(None if r["reduction_vs_reference"] is None
                      else -r["reduction_vs_reference"]),
                 _f(r["aw_rms_gapfilled"]), _f(r["comfort"]), _f(r["mtvv"]), _f(r["vdv"]), _f(r["u_max_abs"], "{:.3f}"),
                 _f(r["latency_p99_ms"], "{:.3f}"), _f(r["missing_samples"], "{:d}"),
                 _f(None if r.get("tyre_force_min_n") is None else r["tyre_force_min_n"] / 1e3,
                    "{:.1f}"), _off_road_ms(r)]
                for r in comp["rows"]]
        out += [("h", 2, "Comparison"),
                ("p", f"Reference: {comp['reference']} ({comp['reference_rule']}); "
                      "'vs reference' is the change of a_w RMS."),
                ("table", head, rows)]
        out += [("img", _FIG_TITLES.get(k, k), v) for k, v in comp["figures"].items()]
    for e in doc["bags"]:
        s = e["scenario"]
        out += [("h", 2, f"Bag: {e['label']}"),
                ("table", ["", "value"], [
                    ["path", f"`{e['path']}`"], ["bag directory", f"`{e['bag_dir']}`"],
                    ["scenario", f"road {_f(s['road_class'])}, {_f(s['speed_kmh'], '{:g}')} "
                                 f"km/h, controller {_f(s['controller'])}, seed "
                                 f"{_f(s['seed'])} (from {_f(s['source'])})"],
                    ["topics used", ", ".join(f"{r}={t}" for r, t in sorted(e["roles"].items()))],
                    ["messages", ", ".join(f"{k} {v}" for k, v in e["message_counts"].items()
                                           if not isinstance(v, dict))],
                    ["accelerometer frame", _f(e["imu_frames"])]])]
        out += _comfort_blocks(e) + _timing_blocks(e) + _signal_blocks(e)
        if e["figures"]:
            out.append(("h", 3, "Figures"))
            out += [("img", _FIG_TITLES.get(k, k), v) for k, v in e["figures"].items()]
        if e["notes"]:
            out += [("h", 3, "Notes"), ("ul", e["notes"])]
    return out


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(bl: list) -> str:
    lines: list[str] = []
    for b in bl:
        kind = b[0]
        if kind == "h":
            lines += ["#" * b[1] + " " + b[2], ""]
        elif kind == "p":
            lines += [b[1], ""]
        elif kind == "ul":
            lines += [f"- {x}" for x in b[1]] + [""]
        elif kind == "table":
            lines.append("| " + " | ".join(_md_cell(h) for h in b[1]) + " |")
            lines.append("|" + "---|" * len(b[1]))
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b[2]]
            lines.append("")
        elif kind == "img":
            lines += [f"**{b[1]}**", "", f"![{b[1]}]({b[2]})", ""]
    return "\n".join(lines)


def _inline(text: str) -> str:
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", html.escape(str(text)))


_CSS = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;"
        "color:#222}table{border-collapse:collapse;margin:.6em 0;font-size:.9em}"
        "td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left}"
        "th{background:#f3f3f3}img{max-width:100%;border:1px solid #eee}"
        "code{background:#f5f5f5;padding:0 .2em}figure{margin:1em 0}")


def render_html(bl: list, base: Path) -> str:
    """HTML with every image read from ``base / path`` and embedded as base64."""
    parts = ["<!DOCTYPE html>", "<html><head><meta charset=\"utf-8\">",
             "<title>seatstack replay analysis</title>", f"<style>{_CSS}</style>",
             "</head><body>"]
    for b in bl:
        kind = b[0]
        if kind == "h":
            parts.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
        elif kind == "p":
            parts.append(f"<p>{_inline(b[1])}</p>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{_inline(x)}</li>" for x in b[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline(h)}</th>" for h in b[1])
            body = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>"
                           for row in b[2])
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif kind == "img":
            data = base64.b64encode((base / b[2]).read_bytes()).decode("ascii")
            parts.append(f"<figure><figcaption><b>{_inline(b[1])}</b></figcaption>"
                         f"<img alt=\"{html.escape(b[1])}\" "
                         f"src=\"data:image/png;base64,{data}\"></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _json_default(v):
    if hasattr(v, "item"):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


def write_report(doc: dict, out: Path, *, html_report: bool = True) -> list[Path]:
    """Write ``summary.json``, ``report.md`` and (unless ``html_report`` is False)
    ``report.html`` into ``out``; return the paths."""
    out = Path(out)
    bl = blocks(doc)
    pj = out / "summary.json"
    pj.write_text(json.dumps(doc, indent=1, default=_json_default, allow_nan=False) + "\n")
    pm = out / "report.md"
    pm.write_text(render_markdown(bl))
    written = [pm, pj]
    if html_report:
        ph = out / "report.html"
        ph.write_text(render_html(bl, out))
        written.insert(1, ph)
    return written

"""Analyse one or several bags: load, recompute the comfort metrics, time the loop, draw.

:func:`analyze` returns the whole result as one JSON-ready dict (``summary.json``); the report
(:mod:`.report`) is rendered from that dict alone, so every number in the report is in it.
"""
from __future__ import annotations

import datetime as _dt
import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from seat_sim.params import GRAVITY_M_S2, TABLE1
from seat_sim.tyre import lost_contact, time_off_road

from seat_common.errors import BagError
from .extract import RunData, find_bag_dir, load_run
from .figures import BagFigures, bag_figures, comparison_figures
from .metrics import comfort_result
from .scenario import scenario
from .timing import loop_timing, sample_period_ns

__all__ = ["analyze", "analyze_bag", "signal_summary", "applied_summary", "SCHEMA",
           "parse_remap"]

#: ``summary.json`` schema id.
SCHEMA = "seatstack.analyze/1"


def parse_remap(items: list[str] | None) -> dict[str, str]:
    """``["imu=/x/imu", ...]`` -> ``{"imu": "/x/imu"}``; a malformed item is a BagError."""
    out: dict[str, str] = {}
    for item in items or []:
        role, sep, topic = item.partition("=")
        if not sep or not role.strip() or not topic.strip():
            raise BagError(f"--topic {item!r} is not ROLE=NAME (e.g. --topic imu=/seat/accel)")
        out[role.strip()] = topic.strip()
    return out


def _clean(v):
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def _stats(v: np.ndarray, scale: float = 1.0) -> dict | None:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    v = v * scale
    return {"rms": float(np.sqrt(np.mean(v * v))), "max_abs": float(np.max(np.abs(v))),
            "min": float(v.min()), "max": float(v.max())}


def signal_summary(d: RunData) -> dict:
    """RMS and extremes of the state, command and tyre force (SI units; None if absent).

    With a tyre force: the minimum total force Z = Z_st + Z_dyn [N] (Z_st of Table 1), the
    samples with lost contact (Z <= 0) and the time off the road they make [s] (each
    recorded sample counts one sample period) with its share of the recorded samples.
    """
    x = d.x
    out = {"seat_displacement_m": _stats(x[:, 0]) if x.size else None,
           "seat_velocity_m_s": _stats(x[:, 1]) if x.size else None,
           "suspension_stroke_m": _stats(x[:, 0] - x[:, 2]) if x.size else None,
           "actuator_force_n": _stats(x[:, 6]) if x.size else None,
           "command_u": _stats(d.u) if d.u.size else None}
    tyre = d.tyre_force_n if d.tyre_force_n.size else d.tyre_dyn
    out["tyre_force_dyn_n"] = _stats(tyre)
    out["tyre_force_source"] = ("/bus/tyre_force" if d.tyre_force_n.size else
                                "state wheel effort" if d.tyre_dyn.size else None)
    if tyre.size:
        z_st = TABLE1.static_tyre_force_n
        total = z_st + tyre
        stamps = d.tyre_stamp_ns if d.tyre_force_n.size else d.state_stamp_ns
        dt_ns = sample_period_ns(stamps) if len(stamps) == tyre.size else None
        out["static_tyre_force_n"] = z_st
        out["tyre_force_min_n"] = _clean(np.nanmin(total)) if np.isfinite(total).any() \
            else None
        out["lost_contact_samples"] = int(np.count_nonzero(lost_contact(total)))
        out["tyre_off_road_s"], out["tyre_off_road_fraction"] = (
            time_off_road(total, dt_ns * 1e-9) if dt_ns else (None, None))
    out["u_max_abs"] = out["command_u"]["max_abs"] if out["command_u"] else None
    out["fa_max_abs_n"] = out["actuator_force_n"]["max_abs"] if out["actuator_force_n"] \
        else None
    return out


def applied_summary(d: RunData, path: Path) -> dict | None:
    """The plant's own record (/seat/applied): steps per reason, the held fraction, the
    longest run of non-fresh steps, and the physics re-simulated from it (None without the
    record, e.g. a bag from another stack)."""
    if not len(d.applied_why):
        return None
    from .resim import applied_counts, plant_from_run, resimulate, road_from_bag
    out: dict = applied_counts(d)
    out["held_fraction"] = _clean((out["steps"] - out["fresh"]) / max(1, out["steps"]))
    out["resim_max_rel_error"] = out["resim_coverage"] = None
    road = d.roles.get("road")
    if road and d.state_stamp_ns.size > 1:
        try:
            run_dir = path if (path / "params.yaml").exists() else path.parent
            res = resimulate(d, road_from_bag(d.path, road), plant_from_run(run_dir))
            out["resim_max_rel_error"], out["resim_coverage"] = res.max_rel_error, res.coverage
        except (BagError, ValueError) as exc:
            out["resim_note"] = str(exc)
    return out


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "bag"


def _default_label(d: RunData, scen: dict, path: Path) -> str:
    if scen.get("road_class") and scen.get("speed_kmh") is not None:
        ctrl = scen.get("controller") or "?"
        return f"{scen['road_class']} {scen['speed_kmh']:g} km/h {ctrl}"
    p = Path(path).resolve()
    return p.name if p.name != "graph" else p.parent.name


def analyze_bag(path: str | Path, *, remap: dict | None = None, label: str | None = None,
                gravity_m_s2: float = GRAVITY_M_S2, fs_hz: float | None = None,
                exposure_h: float = 8.0, plant_diag: str = "seat_sim",
                progress: Callable[[int, int], None] | None = None
                ) -> tuple[dict, BagFigures, dict]:
    """Analyse one bag. Returns (summary entry, figure inputs, scenario)."""
    d = load_run(path, remap, progress=progress)
    scen = scenario(d)
    comfort = comfort_result(d, gravity_m_s2=gravity_m_s2, fs_hz=fs_hz, exposure_h=exposure_h)
    timing = loop_timing(d, plant_diag=plant_diag)
    lab = label or _default_label(d, scen, Path(path))
    notes = list(d.notes) + comfort.notes + timing.notes
    for role, what in (("state", "plant state"), ("command", "actuator command"),
                       ("tyre", "tyre force")):
        if role not in d.roles:
            notes.append(f"no {what} topic ({'--topic ' + role + '=NAME'} to name one): its "
                         "figures and numbers are left out")
    if len(d.imu_frames) > 1:
        notes.append(f"the accelerometer messages carry several frames: {d.imu_frames}")
    cs = comfort.summary()
    entry = {
        "label": lab,
        "path": str(Path(path)),
        "bag_dir": str(d.path),
        "scenario": scen,
        "topics": d.topics,
        "roles": d.roles,
        "imu_frames": d.imu_frames,
        "metrics_source": d.metrics_source or None,
        "aw_rms": cs["aw_rms"],
        "aw_rms_monitor": cs["aw_rms_monitor"],
        "comfort": cs,
        "timing": timing.summary,
        "applied": applied_summary(d, Path(path)),
        "signals": signal_summary(d),
        "message_counts": {"imu": int(d.accel.size), "state": int(d.state_stamp_ns.size),
                           "command": int(d.u.size), "tyre": int(d.tyre_force_n.size),
                           "diagnostics": len(d.diagnostics),
                           "metrics": {k: int(len(v[1])) for k, v in d.metrics.items()}},
        "notes": notes,
    }
    return entry, BagFigures(lab, d, comfort, timing), scen


def _comparison(entries: list[dict]) -> dict:
    ref_i = next((i for i, e in enumerate(entries)
                  if (e["scenario"].get("controller") or "").lower() == "passive"), 0)
    ref = entries[ref_i]
    rows = []
    for e in entries:
        c, t = e["comfort"], e["timing"]
        red = None
        if ref["aw_rms"] and e["aw_rms"] is not None:
            red = 1.0 - e["aw_rms"] / ref["aw_rms"]
        lat = t.get("latency_ms") or {}
        rows.append({
            "label": e["label"], "road_class": e["scenario"].get("road_class"),
            "speed_kmh": e["scenario"].get("speed_kmh"),
            "controller": e["scenario"].get("controller"),
            "aw_rms": e["aw_rms"], "aw_rms_monitor": e["aw_rms_monitor"],
            "aw_rms_gapfilled": c["aw_rms_gapfilled"],
            "reduction_vs_reference": _clean(red), "comfort": c["comfort"],
            "mtvv": c["mtvv"], "vdv": c["vdv"], "crest_factor": c["crest_factor"],
            "duration_s": c["duration_s"],
            "u_max_abs": e["signals"]["u_max_abs"], "fa_max_abs_n": e["signals"]["fa_max_abs_n"],
            "tyre_force_min_n": e["signals"].get("tyre_force_min_n"),
            "tyre_off_road_s": e["signals"].get("tyre_off_road_s"),
            "tyre_off_road_fraction": e["signals"].get("tyre_off_road_fraction"),
            "latency_p99_ms": lat.get("p99"), "missing_samples": t["gaps"]["missing"],
            "held_fraction": (e.get("applied") or {}).get("held_fraction"),
        })
    return {"reference": ref["label"],
            "reference_rule": "the first bag whose controller is 'passive', else the first bag",
            "rows": rows}


def analyze(paths: list[str | Path], out: str | Path, *, remap: dict | None = None,
            labels: list[str] | None = None, gravity_m_s2: float = GRAVITY_M_S2,
            fs_hz: float | None = None, exposure_h: float = 8.0,
            plant_diag: str = "seat_sim", figures: bool = True,
            progress_for: Callable[[str], Callable[[int, int], None] | None] | None = None
            ) -> dict:
    """Analyse bags into ``out`` (figures) and return the summary dict (schema :data:`SCHEMA`).

    ``figures=False`` skips every PNG (numbers only). ``progress_for(path)`` may return a
    ``progress(done_bytes, total_bytes)`` callback.
    """
    out = Path(out)
    labels = list(labels or [])
    if len(labels) > len(paths):
        raise BagError(f"{len(labels)} --label values for {len(paths)} bags")
    for p in paths:                    # every path checked before any long work
        find_bag_dir(p)
    entries, figs_in, scens = [], [], []
    seen: dict[str, int] = {}
    used: set[str] = set()
    for i, p in enumerate(paths):
        cb = progress_for(str(p)) if progress_for else None
        e, f, s = analyze_bag(p, remap=remap, label=labels[i] if i < len(labels) else None,
                              gravity_m_s2=gravity_m_s2, fs_hz=fs_hz, exposure_h=exposure_h,
                              plant_diag=plant_diag, progress=cb)
        n = seen.get(e["label"], 0)
        seen[e["label"]] = n + 1
        if n:
            e["label"] = f.label = f"{e['label']} #{n + 1}"
        slug = _slug(e["label"])
        if slug in used:
            slug = f"{slug}_{i + 1}"
        used.add(slug)
        drawn = bag_figures(f, out / slug) if figures else {}
        e["figures"] = {k: str(v.relative_to(out)) for k, v in drawn.items()}
        f.run = None                   # the comparison needs only the comfort arrays
        entries.append(e)
        figs_in.append(f)
        scens.append(s)
    doc = {
        "schema": SCHEMA,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "method": {
            "gravity_removed_m_s2": gravity_m_s2,
            "accelerometer": "linear_acceleration.z of the recorded IMU messages (specific "
                             "force, REP 145: includes gravity)",
            "weighting": "ISO 2631-1 Wk, bilinear second-order sections, zero initial state, "
                         "no settling (as the live comfort monitor)",
            "agreement_tolerance": 0.01,
        },
        "bags": entries,
        "comparison": None,
    }
    if len(entries) > 1:
        comp = _comparison(entries)
        figs = comparison_figures(figs_in, scens, out) if figures else {}
        comp["figures"] = {k: str(v.relative_to(out)) for k, v in figs.items()}
        doc["comparison"] = comp
    return doc

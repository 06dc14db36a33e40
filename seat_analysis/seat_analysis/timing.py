"""Timing of the recorded control loop, from the stamps and the recorder's receive times.

* **Rate** of the states and commands: messages per second of their span.
* **Period** of the plant: from consecutive state stamps (``header.stamp = t0 + k dt``, so a
  step that was skipped shows as a period of 2 dt), from consecutive receive times (log time:
  what the recorder saw, with DDS and scheduling jitter) and from consecutive send times
  (publish time: the publisher's source timestamp, i.e. the simulator's own period).
* **Latency** state -> command: for each command, the recorder's receive time of the command
  minus its receive time of the state with the same stamp (the command echoes the stamp of the
  state it was computed from). Both times are taken by the same process on the same clock, so
  no clock offset enters. It measures the controller's reaction as the recorder sees it: DDS
  delivery of the state to the controller, the controller's wake-up and computation, and the
  delivery of the command, minus the delivery of the state to the recorder (the two deliveries
  to the recorder are about equal). It is *not* the plant's view, which is in the plant's own
  ``latency_p50_ms`` / ``latency_p99_ms`` on /diagnostics (command receive time at the plant
  minus state publish time). With source timestamps recorded, the send-to-send latency
  (command publish time - state publish time) is also given.
* **Gaps**: sample indices ``k = (stamp - stamp_0) / dt`` that never reached the bag.
* **Plant counters**: the last /diagnostics status of the plant (missed steps, overruns,
  fail-passive steps, latency percentiles measured in the plant).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .extract import RunData

__all__ = ["LoopTiming", "loop_timing", "percentiles", "PERCENTILES", "PLANT_KEYS",
           "find_gaps", "sample_period_ns"]

#: Percentiles reported for every period and latency.
PERCENTILES = (50.0, 90.0, 99.0, 99.9)
#: Plant counters copied from its last /diagnostics (when present).
PLANT_KEYS = ("steps", "published", "missed_steps", "overruns", "overrun_steps",
              "samples_skipped", "fail_passive_steps", "fail_passive_events", "cmd_received", "cmd_foreign",
              "cmd_late", "cmd_nan", "cmd_clamped", "road_late", "lost_contact_steps",
              "latency_p50_ms", "latency_p99_ms", "sim_time_s")
_GAP_LIST = 20


def percentiles(values_ms: np.ndarray) -> dict:
    """``{"n", "min", "p50", "p90", "p99", "p99.9", "max", "mean"}`` of a sample [ms]."""
    v = np.asarray(values_ms, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0}
    out = {"n": int(v.size), "min": float(v.min())}
    for p, q in zip(PERCENTILES, np.percentile(v, PERCENTILES)):
        out[f"p{p:g}"] = float(q)
    out["max"] = float(v.max())
    out["mean"] = float(v.mean())
    return out


def _rate_hz(t_ns: np.ndarray) -> float | None:
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 2 or t[-1] == t[0]:
        return None
    return (t.size - 1) / (abs(int(t[-1]) - int(t[0])) * 1e-9)


def find_gaps(stamps_ns: np.ndarray, dt_ns: int) -> dict:
    """Missing sample indices of a stamp sequence on the grid ``stamp_0 + k dt``.

    Returns
    -------
    dict
        ``expected`` (samples from the first to the last stamp), ``received`` (distinct),
        ``missing``, ``gap_count``, ``longest_gap_samples``, ``duplicates``, ``off_grid``
        (stamps not on the grid), ``gaps``: the first ranges ``[k_first, k_last]`` missing.
    """
    s = np.asarray(stamps_ns, dtype=np.int64)
    if s.size == 0 or dt_ns <= 0:
        return {"expected": 0, "received": 0, "missing": 0, "gap_count": 0,
                "longest_gap_samples": 0, "duplicates": 0, "off_grid": 0, "gaps": []}
    rel = s - s.min()
    k = np.rint(rel / dt_ns).astype(np.int64)
    off_grid = int(np.count_nonzero(np.abs(rel - k * dt_ns) > dt_ns // 100))
    uniq = np.unique(k)
    dk = np.diff(uniq)
    where = np.nonzero(dk > 1)[0]
    gaps = [[int(uniq[i] + 1), int(uniq[i + 1] - 1)] for i in where[:_GAP_LIST]]
    return {"expected": int(uniq[-1] + 1), "received": int(uniq.size),
            "missing": int(uniq[-1] + 1 - uniq.size), "gap_count": int(where.size),
            "longest_gap_samples": int((dk[where] - 1).max()) if where.size else 0,
            "duplicates": int(s.size - uniq.size), "off_grid": off_grid, "gaps": gaps}


def _number(v):
    """A /diagnostics value (a string) as int or float when it is one."""
    try:
        return int(v)
    except (TypeError, ValueError):
        pass
    try:
        f = float(v)
    except (TypeError, ValueError):
        return v
    return f if math.isfinite(f) else None


def sample_period_ns(stamps_ns: np.ndarray) -> int | None:
    """The sampling step of a stamp sequence [ns], robust to gaps and jitter.

    The median of the steps near the shortest common one (within 0.5 to 1.5 times the 10th
    percentile of the steps), so gaps (2 dt, 3 dt ...) do not pull it up. None if the stamps
    never increase.
    """
    ds = np.diff(np.unique(np.asarray(stamps_ns, dtype=np.int64)))
    if ds.size == 0:
        return None
    d10 = float(np.percentile(ds, 10))
    near = ds[(ds >= 0.5 * d10) & (ds <= 1.5 * d10)]
    return int(round(float(np.median(near if near.size else ds))))


@dataclass
class LoopTiming:
    """Timing numbers (``summary``, JSON-ready) and the samples behind the histograms.

    Attributes
    ----------
    summary : dict
        See :func:`loop_timing`.
    latency_ms : ndarray
        State -> command latency per answered state (recorder receive times) [ms].
    period_ms : ndarray
        Plant period per step: consecutive state send times (publish_time) if recorded,
        else receive times [ms].
    period_source : str
    notes : list of str
    """

    summary: dict
    latency_ms: np.ndarray
    period_ms: np.ndarray
    period_source: str
    notes: list = field(default_factory=list)


def loop_timing(d: RunData, *, plant_diag: str = "seat_sim",
                controller_diag: str = "controller") -> LoopTiming:
    """Timing of the recorded loop (see module doc). Missing topics give ``None`` entries.

    Parameters
    ----------
    d : RunData
    plant_diag, controller_diag : str
        Text contained in the /diagnostics status names of the plant and the controller.
    """
    notes: list[str] = []
    out: dict = {}
    st_ns, st_log, st_pub = d.state_stamp_ns, d.state_log_ns, d.state_publish_ns
    have_state = st_ns.size >= 2
    dt_ns = sample_period_ns(st_ns if have_state else d.imu_stamp_ns)
    out["sample_period_s"] = dt_ns * 1e-9 if dt_ns else None
    out["nominal_rate_hz"] = 1e9 / dt_ns if dt_ns else None
    ref = "state" if have_state else "imu"
    ref_ns = st_ns if have_state else d.imu_stamp_ns
    out["gaps_source"] = ref
    out["gaps"] = find_gaps(ref_ns, dt_ns or 0)
    out["imu_gaps"] = find_gaps(d.imu_stamp_ns, dt_ns or 0) if d.imu_stamp_ns.size else None
    out["state"] = None
    period_ms, period_source = np.zeros(0), ""
    if have_state:
        srt = np.sort(st_ns)
        st = {"count": int(st_ns.size), "rate_hz": _rate_hz(srt),
              "rate_receive_hz": _rate_hz(st_log),
              "period_stamp_ms": percentiles(np.diff(srt) * 1e-6),
              "period_receive_ms": percentiles(np.diff(st_log) * 1e-6)}
        real_pub = st_pub.size == st_log.size and np.any(st_pub != st_log)
        st["period_send_ms"] = percentiles(np.diff(st_pub) * 1e-6) if real_pub else None
        out["state"] = st
        if real_pub:
            period_ms, period_source = np.diff(st_pub) * 1e-6, "state send times (publish_time)"
        else:
            period_ms, period_source = np.diff(st_log) * 1e-6, "state receive times (log_time)"
    else:
        notes.append("no plant state recorded: no loop period, gaps from the accelerometer")
    out["command"] = None
    lat = np.zeros(0)
    if d.cmd_stamp_ns.size and have_state:
        order = np.argsort(st_ns, kind="stable")
        s_sorted = st_ns[order]
        i = np.searchsorted(s_sorted, d.cmd_stamp_ns)
        i_c = np.minimum(i, s_sorted.size - 1)
        match = s_sorted[i_c] == d.cmd_stamp_ns
        j = order[i_c[match]]
        lat = (d.cmd_log_ns[match] - st_log[j]) * 1e-6
        lat_send = None
        real_pub = d.cmd_publish_ns.size == d.cmd_log_ns.size and \
            np.any(d.cmd_publish_ns != d.cmd_log_ns) and np.any(st_pub != st_log)
        if real_pub:
            lat_send = percentiles((d.cmd_publish_ns[match] - st_pub[j]) * 1e-6)
        answered = np.unique(d.cmd_stamp_ns[match]).size
        out["command"] = {
            "count": int(d.cmd_stamp_ns.size),
            "rate_hz": _rate_hz(np.sort(d.cmd_log_ns)),
            "answered_states": int(answered),
            "answered_fraction": answered / st_ns.size,
            "unmatched_commands": int((~match).sum()),
            "duplicate_answers": int(match.sum() - answered),
            "period_receive_ms": percentiles(np.diff(np.sort(d.cmd_log_ns)) * 1e-6),
        }
        out["latency_ms"] = percentiles(lat)
        out["latency_send_ms"] = lat_send
        if (~match).any():
            notes.append(f"{int((~match).sum())} commands carry a stamp of no recorded state")
    else:
        out["latency_ms"] = None
        out["latency_send_ms"] = None
        if not d.cmd_stamp_ns.size:
            notes.append("no commands recorded: no state -> command latency")
    out["latency_definition"] = (
        "command log time minus the log time of the state with the same stamp, both received "
        "by the recorder (controller reaction incl. DDS delivery, as the recorder sees it)")
    plant = d.last_diagnostic(plant_diag)
    out["plant"] = ({k: _number(plant["values"][k]) for k in PLANT_KEYS
                     if k in plant["values"]} | {"status": plant["message"],
                                                 "level": plant["level"]}) if plant else None
    if plant is None:
        notes.append(f"no /diagnostics status named like {plant_diag!r}: no plant counters")
    ctrl = d.last_diagnostic(controller_diag)
    out["controller"] = ({k: _number(v) for k, v in ctrl["values"].items()}
                         | {"status": ctrl["message"], "level": ctrl["level"]}) if ctrl else None
    rec = d.last_diagnostic("recorder")
    out["recorder_drops"] = _number(rec["values"].get("drops")) if rec else None
    return LoopTiming(out, lat, period_ms, period_source, notes)

"""The comfort summary ``seatstack run`` prints: what the graph measured, beside the offline
engine's result for the same scenario and seed."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from seat_control.comfort.metrics import evaluate
from seat_sim.params import GRAVITY_M_S2

from .extract import load_run
from seat_study.engine import Scenario, run_scenario

__all__ = ["summarize_run", "print_summary", "rate_hz", "uniform_accel", "LONG_DRIVE_S"]

#: drives longer than this [s] get the bounded-memory summary (:func:`_summarize_long`):
#: the full one holds every 1 kHz topic, the re-simulation and the offline drive in memory,
#: 1.4 GB at the end of a 30 min drive (benchmarks/bench_shift_memory.py), so ~20 GB after
#: an 8 h shift
LONG_DRIVE_S = 600.0


def rate_hz(stamps_ns: np.ndarray) -> float:
    """Mean rate of a stamp sequence [Hz] (count - 1 over the span)."""
    if len(stamps_ns) < 2:
        return float("nan")
    return (len(stamps_ns) - 1) / ((stamps_ns[-1] - stamps_ns[0]) * 1e-9)


def uniform_accel(d, dt_s: float = 1e-3) -> tuple[np.ndarray, int]:
    """Seat acceleration without gravity on the uniform 1 kHz grid of the stamps [m/s^2].

    Samples the plant skipped on an overrun (their stamps are missing) are filled by linear
    interpolation (:func:`seat_control.comfort.fill_gaps`), so the Wk filter sees a uniform
    record; returns (accel, n_filled).
    """
    from seat_control.comfort import fill_gaps
    k = np.round(d.imu_t / dt_s).astype(np.int64)
    return fill_gaps(k, d.accel - GRAVITY_M_S2)


def summarize_run(run_dir: Path, opt=None, offline: bool = True, estimator: str = "none",
                  kalman_design_speed_kmh: float = 80.0,
                  kalman_force_sensor: bool = False,
                  level_corner_hz: float | None = None) -> dict:
    """Comfort, rates and plant counters of a run; with ``offline``, the offline engine's
    result for the same drive beside them (with ``estimator`` "kalman": the same filter
    in the offline loop, designed as the controller node's parameters say; its road-level
    reference at ``level_corner_hz``, None: the default).

    A drive longer than :data:`LONG_DRIVE_S` gets :func:`_summarize_long` instead."""
    if opt is not None and opt.drive_duration_s() > LONG_DRIVE_S:
        return _summarize_long(run_dir, opt)
    d = load_run(run_dir)
    out: dict = {"run_dir": str(run_dir), "samples": int(len(d.accel))}
    a, gaps = uniform_accel(d)
    out["missing_samples"] = gaps
    m = evaluate(a, 1000.0)
    out["aw_rms_replay"] = m.aw_rms
    out["comfort"] = list(m.comfort)
    out["mtvv"] = m.mtvv
    out["vdv"] = m.vdv
    live = d.metrics.get("aw_rms")
    out["aw_rms_monitor"] = float(live[1][-1]) if live is not None and len(live[1]) else None
    out["u_max_abs"] = float(np.max(np.abs(d.u))) if len(d.u) else 0.0
    out["fa_max_abs"] = float(np.max(np.abs(d.x[:, 6]))) if len(d.x) else 0.0
    out["rates_hz"] = {"imu": rate_hz(np.round(d.imu_t * 1e9).astype(np.int64)),
                       "state": rate_hz(d.state_stamp_ns),
                       # answers per second of plant time (in lockstep the wall clock
                       # says nothing about the loop): distinct states answered
                       "command": rate_hz(np.unique(d.cmd_stamp_ns[~d.cmd_notice]))}
    sim = (d.last_diagnostic("seat_sim") or d.last_diagnostic("seat_driver")
           or d.last_diagnostic("seat_canopen"))
    if sim:
        out["sim"] = sim["values"]
    if len(d.applied_why):
        from .resim import applied_counts
        out["applied"] = applied_counts(d)
        if opt is not None and opt.plant == "sim" and not getattr(opt, "compose", False):
            res = _resim(run_dir, d)
            if res is not None:
                out["resim_rel_error"] = res.max_rel_error
                out["resim_coverage"] = res.coverage
    if offline and opt is not None and not opt.road_csv:
        sc = Scenario(road_class=opt.road, speed_kmh=opt.speed_kmh, distance_m=None,
                      duration_s=len(a) / 1000.0, seed=opt.seed, controller=opt.controller,
                      road_events=tuple(getattr(opt, "road_events", ())),
                      level_corner_hz=level_corner_hz)
        if estimator == "kalman":
            from seat_control.estimation import seat_kit

            from seat_study.estimation import estimated_drive
            tr = estimated_drive(sc, kalman_design_speed_kmh,
                                 sensors=seat_kit(kalman_force_sensor))
            me = evaluate(tr.accel, 1000.0)
            out["offline"] = {"aw_rms": me.aw_rms, "u_max_abs": float(np.max(np.abs(tr.u))),
                              "fa_max_abs": float(np.max(np.abs(tr.x[:, 6]))),
                              "comfort": list(me.comfort), "estimator": "kalman"}
        else:
            r = run_scenario(sc)
            out["offline"] = {"aw_rms": r.summary["aw_rms"], "u_max_abs": r.summary["u_max_abs"],
                              "fa_max_abs": r.summary["fa_max_abs"],
                              "comfort": r.summary["comfort"]}
    return out


def _summarize_long(run_dir: Path, opt) -> dict:
    """The summary of a long drive, in memory that does not grow with the drive.

    It reads only what the graph computed while driving: the comfort monitor's live metrics
    (a_w RMS, MTVV and VDV over the whole drive, a few per second) and the plant's last
    /diagnostics counters, and takes the message rates from the bag's metadata. The checks
    that hold the whole record in memory (a_w recomputed from the bag, the plant's record
    re-simulated, the offline drive beside it) are left to ``seatstack analyze RUN``.
    """
    from seat_common.bag import bag_info
    from seat_control.comfort import classify

    from .extract import METRIC_ROLES, find_bag_dir
    d = load_run(run_dir, only=set(METRIC_ROLES) | {"diagnostics"})
    info = bag_info(find_bag_dir(run_dir))
    drive_s = opt.drive_duration_s()

    def last(name: str):
        m = d.metrics.get(name)
        return float(m[1][-1]) if m is not None and len(m[1]) else None

    aw = last("aw_rms")
    rates, counts = {}, {}
    for role, topic in (("imu", "/seat/imu"), ("state", "/seat/state"),
                        ("command", "/seat/actuator_cmd")):
        full = f"{opt.namespace.rstrip('/')}{topic}" if opt.namespace else topic
        counts[role] = n = int(info.topic_counts.get(full, 0))
        rates[role] = (n - 1) / drive_s if n else float("nan")
    out: dict = {"run_dir": str(run_dir), "long_drive": True, "samples": counts["imu"],
                 "missing_samples": 0, "aw_rms_replay": None, "aw_rms_monitor": aw,
                 "comfort": classify(aw) if aw is not None else ["no data"],
                 "mtvv": last("mtvv"), "vdv": last("vdv"), "u_max_abs": None,
                 "fa_max_abs": None, "rates_hz": rates}
    sim = (d.last_diagnostic("seat_sim") or d.last_diagnostic("seat_driver")
           or d.last_diagnostic("seat_canopen"))
    if sim:
        out["sim"] = sim["values"]
    return out


def _resim(run_dir: Path, d):
    """The states re-simulated from the plant's record (analysis.resim.Resimulation), or
    None if the record cannot be replayed (e.g. a road with gaps)."""
    from .resim import plant_from_run, resimulate, road_from_bag
    from seat_common.errors import BagError
    try:
        zeta = road_from_bag(Path(run_dir) / "graph" if (Path(run_dir) / "graph").is_dir()
                             else run_dir)
        return resimulate(d, zeta, plant_from_run(run_dir))
    except (BagError, ValueError):
        return None


def _f(v, fmt="{:.4f}"):
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def print_summary(s: dict) -> None:
    off = s.get("offline", {})
    print("")
    if s.get("long_drive"):
        print(f"long drive (> {LONG_DRIVE_S / 60:g} min): the summary holds what the graph "
              "computed live; the checks that read the whole bag into memory (a_w from the "
              f"bag, re-simulation, offline drive) are skipped: seatstack analyze "
              f"{s['run_dir']} --out DIR runs the analysis")
    print(f"comfort summary ({s['samples']} accelerometer samples"
          + (f", {s['missing_samples']} skipped by overruns and interpolated"
             if s.get("missing_samples") else "") + ")")
    print(f"  {'':<28}{'graph':>12}{'offline':>12}")
    print(f"  {'a_w RMS [m/s^2] (monitor)':<28}{_f(s['aw_rms_monitor']):>12}"
          f"{_f(off.get('aw_rms')):>12}")
    print(f"  {'a_w RMS [m/s^2] (from bag)':<28}{_f(s['aw_rms_replay']):>12}")
    if off.get("aw_rms") and s.get("aw_rms_replay"):
        print(f"  {'difference graph/offline':<28}"
              f"{100 * (s['aw_rms_replay'] / off['aw_rms'] - 1):>11.2f}%")
    print(f"  {'max |u| [-]':<28}{_f(s['u_max_abs'], '{:.3f}'):>12}"
          f"{_f(off.get('u_max_abs'), '{:.3f}'):>12}")
    print(f"  {'max |Fa| [N]':<28}{_f(s['fa_max_abs'], '{:.1f}'):>12}"
          f"{_f(off.get('fa_max_abs'), '{:.1f}'):>12}")
    print(f"  comfort (Table 4): {', '.join(s['comfort'])}")
    print(f"  MTVV {_f(s['mtvv'], '{:.3f}')} m/s^2, VDV {_f(s['vdv'], '{:.3f}')} m/s^1.75")
    r = s["rates_hz"]
    print(f"  rates: imu {_f(r['imu'], '{:.1f}')} Hz, state {_f(r['state'], '{:.1f}')} Hz, "
          f"command {_f(r['command'], '{:.1f}')} Hz")
    ap = s.get("applied")
    if ap and ap["steps"]:
        n = ap["steps"]
        print(f"  applied (plant's record): fresh {ap['fresh']}, held {ap['held']}, passive "
              f"{ap['passive']}, refused {ap['refused']}, conflict {ap['conflict']} of {n} "
              f"steps; held fraction {100 * (n - ap['fresh']) / n:.2f} %, longest non-fresh "
              f"run {ap['longest_non_fresh']} steps")
    if s.get("resim_rel_error") is not None:
        cov = s.get("resim_coverage", 1.0)
        print(f"  physics re-simulated from the record: max relative error "
              f"{s['resim_rel_error']:.1e}" + ("" if cov >= 1.0 else
                                               f" over {100 * cov:.1f} % of the steps (the "
                                               "rest have no recorded state)"))
    sim = s.get("sim")
    if sim:
        keys = ("steps", "missed_steps", "fail_passive_steps", "overruns", "samples_skipped",
                "latency_p50_ms", "latency_p99_ms")
        print("  plant: " + ", ".join(f"{k} {sim[k]}" for k in keys if k in sim))
    print(f"  bag: {s['run_dir']}")

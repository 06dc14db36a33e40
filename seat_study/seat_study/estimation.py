"""Control from measurable signals: full-state LQR vs LQR + Kalman filter vs LQG vs passive.

All 14 scenarios of the paper (``PAPER_SCENARIOS``) over seeds, with sensor noise on. No ROS.

Variants (:data:`VARIANTS`):

``passive``   the passive seat (engine, as ``seatstack study``);
``lqr-full``  the paper's Bryson LQR fed the true 7 states (engine, as ``seatstack study``);
``lqr-kf``    the same gain fed the Kalman estimate from the seat kit (seat and floor
              accelerometers, stroke sensor; noisy), :func:`seat_control.estimation.design_kalman`;
``lqg-rel``   LQR weighting only measurable outputs (stroke, seat velocity, seat acceleration)
              designed on the relative coordinates, with the same filter
              (:func:`seat_control.estimation.design_lqg`).

Typical use (what ``seatstack study`` calls)::

    from .estimation import run_estimation_comparison, write_estimation_outputs
    rows = run_estimation_comparison(seeds=range(5), distance_m=250.0)
    paths = write_estimation_outputs(rows, out_dir)   # estimation.json, .md, .png
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

from road_profile.iso8608 import road_class as _road_class
from seat_control.closed_loop_est import simulate_estimated
from seat_control.controllers import make_controller
from seat_control.comfort.metrics import evaluate
from seat_control.estimation import (DEFAULT_ACCEL_BIAS_DRIFT_M_S2_SQRT_S,
                                     DEFAULT_ACTUATOR_NOISE_N, DEFAULT_DESIGN_ROAD_CLASS,
                                     DEFAULT_FORCE_DRIFT_N_SQRT_S, DEFAULT_ROAD_CORNER_CYCLES_M,
                                     SensorSpec, design_kalman)
from seat_sim.discrete import discretize
from seat_sim.model import Z1, Z2, equilibrium_state
from seat_sim.params import TABLE1, BusSeatParams

from .engine import PAPER_SCENARIOS, Scenario, controller_for, road_samples, run_scenario
from .errors import StudyError

__all__ = ["VARIANTS", "VARIANT_LABELS", "ESTIMATION_KEYS", "run_estimation_comparison",
           "aggregate_estimation", "write_estimation_outputs", "estimated_drive", "lqg_drive"]

#: Variants compared, in table order.
VARIANTS = ("passive", "lqr-full", "lqr-kf", "lqg-rel")
VARIANT_LABELS = {
    "passive": "passive",
    "lqr-full": "LQR, full state (paper)",
    "lqr-kf": "LQR + Kalman (seat kit)",
    "lqg-rel": "LQG on measurable outputs",
}
#: Keys of one row returned by :func:`run_estimation_comparison`.
ESTIMATION_KEYS = ("road_class", "speed_kmh", "seed", "distance_m", "variant", "aw_rms",
                   "u_max_abs", "z1_rms_m", "stroke_rms_m", "sensors", "noise",
                   "design_road_class")
#: Second element of the sensor-noise seed: noise stream independent of the road's phases.
NOISE_STREAM = 2631


@lru_cache(maxsize=128)
def _kalman(params, sensors, road, speed_kmh, dt_s, corner, act, drift, bias_drift):
    return design_kalman(params, sensors, road, speed_kmh, dt_s, road_corner_cycles_m=corner,
                         actuator_noise_n=act, force_drift_n_sqrt_s=drift,
                         accel_bias_drift_m_s2_sqrt_s=bias_drift)


@lru_cache(maxsize=16)
def _model(params, dt_s):
    return discretize(params, dt_s)


def estimated_drive(sc: Scenario, design_speed_kmh: float = 80.0, *,
                    sensors: SensorSpec | None = None, noise: bool = False):
    """Scenario ``sc`` with its feedback law on the Kalman estimate, designed as the
    controller node designs it (Table 1, :class:`SensorSpec` (), ``design_speed_kmh`` -- the
    node's ``kalman_design_speed_kmh`` --, the default design road): the offline reference of
    a graph run with ``estimator: kalman``. Noise-free sensors by default, as the simulator
    node publishes them. Returns :class:`seat_control.closed_loop_est.EstimatedTrajectory`.
    """
    sensors = SensorSpec() if sensors is None else sensors
    kd = design_kalman(TABLE1, sensors, speed_kmh=float(design_speed_kmh), dt_s=sc.dt_s)
    zeta = road_samples(sc)
    return simulate_estimated(_model(sc.plant, sc.dt_s), kd, controller_for(sc), zeta,
                              equilibrium_state(zeta[0]), seed=[sc.seed, NOISE_STREAM],
                              noise=noise)


def lqg_drive(sc: Scenario, zeta: np.ndarray, *, noise: bool = True):
    """Scenario ``sc`` under the LQG on measurable outputs (``lqg-rel``): its filter on the
    seat kit's sensors, designed for the default design road at the scenario's speed, with
    the sensor noise of :func:`run_estimation_comparison`. Both are designed on Table 1,
    whatever ``sc.plant``. Returns an :class:`~seat_control.closed_loop_est.EstimatedTrajectory`.
    """
    kd = _kalman(TABLE1, SensorSpec(), DEFAULT_DESIGN_ROAD_CLASS, float(sc.speed_kmh), sc.dt_s,
                 float(DEFAULT_ROAD_CORNER_CYCLES_M), float(DEFAULT_ACTUATOR_NOISE_N),
                 float(DEFAULT_FORCE_DRIFT_N_SQRT_S),
                 float(DEFAULT_ACCEL_BIAS_DRIFT_M_S2_SQRT_S))
    law = make_controller("lqg", TABLE1, level_corner_hz=sc.level_corner_hz, dt_s=sc.dt_s)
    return simulate_estimated(_model(sc.plant, sc.dt_s), kd, law, zeta,
                              equilibrium_state(zeta[0]), seed=[sc.seed, NOISE_STREAM],
                              noise=noise)


def _check(seeds, distance_m, variants, scenarios) -> tuple[list[int], list[tuple[str, float]]]:
    seeds = list(seeds)
    if not seeds:
        raise StudyError("seeds must hold at least one seed")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise StudyError(f"seeds must be integers >= 0, got {s!r}")
    if not (isinstance(distance_m, (int, float)) and math.isfinite(distance_m)
            and distance_m > 0):
        raise StudyError(f"distance_m must be a finite number > 0 m, got {distance_m!r}")
    for v in variants:
        if v not in VARIANTS:
            raise StudyError(f"unknown variant {v!r}; choose from {', '.join(VARIANTS)}")
    scen = []
    for c, v in scenarios:
        _road_class(c)  # RoadError names an unknown class
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise StudyError(f"scenario speed must be > 0 km/h, got {v!r}")
        scen.append((c, float(v)))
    return [int(s) for s in seeds], scen


def run_estimation_comparison(
    seeds: Iterable[int] = (0, 1, 2, 3, 4),
    distance_m: float = 250.0,
    *,
    scenarios: Sequence[tuple[str, float]] = PAPER_SCENARIOS,
    variants: Sequence[str] = VARIANTS,
    sensors: SensorSpec | None = None,
    noise: bool = True,
    design_road_class: str | None = DEFAULT_DESIGN_ROAD_CLASS,
    design_speed_kmh: float | None = None,
    road_corner_cycles_m: float = DEFAULT_ROAD_CORNER_CYCLES_M,
    actuator_noise_n: float = DEFAULT_ACTUATOR_NOISE_N,
    force_drift_n_sqrt_s: float = DEFAULT_FORCE_DRIFT_N_SQRT_S,
    accel_bias_drift_m_s2_sqrt_s: float = DEFAULT_ACCEL_BIAS_DRIFT_M_S2_SQRT_S,
    sensor_bias: Sequence[float] | None = None,
    plant: BusSeatParams = TABLE1,
    progress: Callable[[int, int, str], None] | None = None,
) -> list[dict]:
    """Run every (scenario, seed, variant) and return one row per run.

    Parameters
    ----------
    seeds : iterable of int
        Road seeds (>= 0); the sensor noise of seed s uses ``default_rng([s, 2631])``.
    distance_m : float
        Road length per run [m].
    scenarios : sequence of (road class, speed km/h), keyword
        Default: the paper's 14.
    variants : sequence of str, keyword
        Subset of :data:`VARIANTS`.
    sensors : SensorSpec, keyword
        Sensor set and noise of the estimated variants (default: the seat kit).
    noise : bool, keyword
        Sensor noise on (True) or off.
    design_road_class : str or None, keyword
        Road class the filter is designed for, whatever the road (default ``"D"``, see
        ``docs/estimation.md``); None designs each scenario's filter for its own class.
    design_speed_kmh : float or None, keyword
        Speed the filter is designed for; None (default) uses each scenario's speed (a node
        schedules the gain on the bus speed).
    road_corner_cycles_m, actuator_noise_n : float, keyword
        Passed to :func:`seat_control.estimation.design_kalman`.
    force_drift_n_sqrt_s, accel_bias_drift_m_s2_sqrt_s : float, keyword
        Passed to :func:`seat_control.estimation.design_kalman`.
    sensor_bias : sequence of float, keyword
        Constant offset of each sensor of ``sensors`` [SI] in the estimated variants.
    plant : BusSeatParams, keyword
        Simulated plant; every controller and filter is designed on Table 1.
    progress : callable, keyword
        ``progress(done, total, label)`` after each run.

    Returns
    -------
    list of dict
        Keys :data:`ESTIMATION_KEYS`: ``aw_rms`` [m/s^2] (ISO 2631-1 Wk-weighted RMS of the
        true seat acceleration), ``u_max_abs`` [-], ``z1_rms_m``, ``stroke_rms_m`` [m].
    """
    sensors = SensorSpec() if sensors is None else sensors
    seeds_l, scen = _check(seeds, distance_m, variants, scenarios)
    if design_road_class is not None:
        _road_class(design_road_class)
    if design_speed_kmh is not None and not (
            isinstance(design_speed_kmh, (int, float)) and math.isfinite(design_speed_kmh)
            and design_speed_kmh > 0):
        raise StudyError(f"design_speed_kmh must be > 0 km/h, got {design_speed_kmh!r}")
    total = len(scen) * len(seeds_l) * len(variants)
    done = 0
    rows: list[dict] = []
    for cls, v in scen:
        for seed in seeds_l:
            base = Scenario(road_class=cls, speed_kmh=v, distance_m=float(distance_m),
                            seed=seed, plant=plant, design=TABLE1)
            zeta = road_samples(base)
            model = _model(plant, base.dt_s)
            fs = 1.0 / base.dt_s
            for var in variants:
                if var in ("passive", "lqr-full"):
                    sc = Scenario(road_class=cls, speed_kmh=v, distance_m=float(distance_m),
                                  seed=seed, plant=plant, design=TABLE1,
                                  controller="passive" if var == "passive" else "lqr")
                    r = run_scenario(sc, zeta)
                    x, u, acc = r.trajectory.x, r.trajectory.u, r.trajectory.accel
                else:
                    kd = _kalman(TABLE1, sensors, design_road_class or cls,
                                 float(design_speed_kmh or v), base.dt_s,
                                 float(road_corner_cycles_m), float(actuator_noise_n),
                                 float(force_drift_n_sqrt_s),
                                 float(accel_bias_drift_m_s2_sqrt_s))
                    K = controller_for(Scenario(controller="lqr" if var == "lqr-kf"
                                                else "lqg"))
                    tr = simulate_estimated(model, kd, K, zeta, equilibrium_state(zeta[0]),
                                            seed=[seed, NOISE_STREAM], noise=noise,
                                            bias=sensor_bias)
                    x, u, acc = tr.x, tr.u, tr.accel
                rows.append({
                    "road_class": cls, "speed_kmh": float(v), "seed": seed,
                    "distance_m": float(len(zeta) * base.dt_s * v / 3.6), "variant": var,
                    "aw_rms": float(evaluate(acc, fs).aw_rms),
                    "u_max_abs": float(np.max(np.abs(u))),
                    "z1_rms_m": float(np.sqrt(np.mean(x[:, Z1] ** 2))),
                    "stroke_rms_m": float(np.sqrt(np.mean((x[:, Z1] - x[:, Z2]) ** 2))),
                    "sensors": list(sensors.sensors) if var in ("lqr-kf", "lqg-rel") else [],
                    "noise": bool(noise) if var in ("lqr-kf", "lqg-rel") else False,
                    "design_road_class": (design_road_class or cls)
                    if var in ("lqr-kf", "lqg-rel") else None,
                })
                done += 1
                if progress:
                    progress(done, total, f"{cls} {v:g} km/h {var} seed {seed}")
    return rows


def aggregate_estimation(rows: Sequence[dict]) -> list[dict]:
    """Mean and s.d. of aw_rms per (class, speed, variant), and the ratio to ``lqr-full``.

    Returns
    -------
    list of dict
        Keys ``road_class, speed_kmh, variant, n_seeds, aw_rms_mean, aw_rms_std,
        ratio_to_full`` (mean of the per-seed ratios aw / aw_lqr-full, same seed; None when
        ``lqr-full`` was not run), ``u_max_abs_max``.
    """
    full = {(r["road_class"], r["speed_kmh"], r["seed"]): r["aw_rms"] for r in rows
            if r["variant"] == "lqr-full"}
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["road_class"], r["speed_kmh"], r["variant"]), []).append(r)
    order = {v: i for i, v in enumerate(VARIANTS)}
    out = []
    for (c, v, var), rs in sorted(groups.items(),
                                  key=lambda kv: (kv[0][0], kv[0][1], order[kv[0][2]])):
        aw = np.array([r["aw_rms"] for r in rs])
        ratios = [r["aw_rms"] / full[(c, v, r["seed"])] for r in rs
                  if (c, v, r["seed"]) in full]
        out.append({"road_class": c, "speed_kmh": v, "variant": var, "n_seeds": len(rs),
                    "aw_rms_mean": float(aw.mean()),
                    "aw_rms_std": float(aw.std(ddof=1)) if len(rs) > 1 else 0.0,
                    "ratio_to_full": float(np.mean(ratios)) if ratios else None,
                    "u_max_abs_max": float(max(r["u_max_abs"] for r in rs))})
    return out


def _markdown(rows: Sequence[dict], agg: list[dict]) -> str:
    variants = [v for v in VARIANTS if any(a["variant"] == v for a in agg)]
    key = {(a["road_class"], a["speed_kmh"], a["variant"]): a for a in agg}
    scen = sorted({(a["road_class"], a["speed_kmh"]) for a in agg})
    seeds = sorted({r["seed"] for r in rows})
    dist = sorted({round(r["distance_m"]) for r in rows})
    est = [r for r in rows if r["variant"] in ("lqr-kf", "lqg-rel")]
    sens = est[0]["sensors"] if est else []
    noise = est[0]["noise"] if est else False
    dcls = sorted({r["design_road_class"] for r in est})
    dtxt = ("each scenario's own class" if len(dcls) > 1 or (dcls and all(
        r["design_road_class"] == r["road_class"] for r in est)) else
        f"class {dcls[0]}" if dcls else "-")
    lines = [
        "# Control from measurable signals: a_w [m/s²] by variant",
        "",
        f"ISO 2631-1 Wk-weighted RMS of the true seat acceleration, mean over seeds {seeds} "
        f"(± 1 s.d.), {'/'.join(str(d) for d in dist)} m per run, 1 kHz. Estimated variants: "
        f"sensors {', '.join(sens) or '-'}, noise {'on' if noise else 'off'}, filter designed "
        f"for {dtxt}. "
        "Δ = mean over seeds of aw / aw(LQR full state) − 1.",
        "",
    ]
    head = "| class | speed km/h |"
    rule = "|---|---|"
    for v in variants:
        head += f" {VARIANT_LABELS[v]} |"
        rule += "---|"
        if v in ("lqr-kf", "lqg-rel") and "lqr-full" in variants:
            head += " Δ |"
            rule += "---|"
    lines += [head, rule]
    for c, s in scen:
        line = f"| {c} | {s:g} |"
        for v in variants:
            a = key.get((c, s, v))
            if a is None:
                line += " - |" + (" - |" if v in ("lqr-kf", "lqg-rel")
                                  and "lqr-full" in variants else "")
                continue
            line += f" {a['aw_rms_mean']:.3f} ± {a['aw_rms_std']:.3f} |"
            if v in ("lqr-kf", "lqg-rel") and "lqr-full" in variants:
                rt = a["ratio_to_full"]
                line += f" {100 * (rt - 1):+.1f} % |" if rt is not None else " - |"
        lines.append(line)
    lines.append("")
    for v in ("lqr-kf", "lqg-rel"):
        rts = [a["ratio_to_full"] for a in agg if a["variant"] == v
               and a["ratio_to_full"] is not None]
        if rts:
            lines.append(f"- {VARIANT_LABELS[v]}: Δ mean {100 * (np.mean(rts) - 1):+.1f} %, "
                         f"worst {100 * (max(rts) - 1):+.1f} %, best {100 * (min(rts) - 1):+.1f} "
                         f"% over {len(rts)} scenarios.")
    lines.append("")
    return "\n".join(lines)


def _figure(agg: list[dict], path: Path) -> Path:
    from .plotting import new_figure, save

    classes = sorted({a["road_class"] for a in agg})
    ncols = min(2, len(classes))
    nrows = math.ceil(len(classes) / ncols)
    fig, axes = new_figure(nrows, ncols, w=10 if ncols > 1 else 6, h=3.2)
    style = {"passive": dict(color="#d62728", marker="s"),
             "lqr-full": dict(color="#1f77b4", marker="o"),
             "lqr-kf": dict(color="#2ca02c", marker="^", ls="--"),
             "lqg-rel": dict(color="#9467bd", marker="v", ls=":")}
    for i, c in enumerate(classes):
        ax = axes[i // ncols, i % ncols]
        for v in VARIANTS:
            pts = sorted((a["speed_kmh"], a["aw_rms_mean"], a["aw_rms_std"]) for a in agg
                         if a["road_class"] == c and a["variant"] == v)
            if not pts:
                continue
            s, m, sd = (np.array(t) for t in zip(*pts))
            ax.errorbar(s, m, yerr=sd, capsize=2, lw=1.0, ms=4, label=VARIANT_LABELS[v],
                        **style[v])
        ax.set_title(f"road class {c}")
        ax.set_xlabel("bus speed [km/h]")
        ax.set_ylabel("a_w [m/s²]")
        ax.grid(alpha=0.3)
    for j in range(len(classes), nrows * ncols):
        axes[j // ncols, j % ncols].set_visible(False)
    axes[0, 0].legend(fontsize=7)
    return save(fig, path)


def write_estimation_outputs(rows: Sequence[dict], out_dir: str | Path) -> list[Path]:
    """Write ``estimation.json`` (runs and aggregate), ``estimation.md`` and ``estimation.png``.

    Parameters
    ----------
    rows : sequence of dict
        Output of :func:`run_estimation_comparison`.
    out_dir : path
        Directory (created if needed).

    Returns
    -------
    list of Path
        The three files, in that order.
    """
    rows = list(rows)
    if not rows:
        raise StudyError("write_estimation_outputs needs at least one run (rows is empty)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    agg = aggregate_estimation(rows)
    pj = out / "estimation.json"
    pj.write_text(json.dumps({"runs": rows, "aggregate": agg,
                              "variants": VARIANT_LABELS, "dt_s": 1e-3}, indent=1))
    pm = out / "estimation.md"
    pm.write_text(_markdown(rows, agg))
    pp = _figure(agg, out / "estimation.png")
    return [pj, pm, pp]

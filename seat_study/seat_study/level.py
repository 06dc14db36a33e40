"""What the road-level reference costs and what it buys (no ROS): the a_w of every controller
on the paper's 14 scenarios with the reference off (absolute heights) and on, and each
controller's command and stroke after a rise of the road (5 and 10 cm steps, a 6 % grade).

The checks of tests/test_level.py, the table of docs/controllers.md ("Road level") and
``tools/level_cost.py`` all call these functions.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace

import numpy as np

from road_profile.events import Grade, Step

from .engine import PAPER_SCENARIOS, Scenario, road_samples, run_scenario

__all__ = ["RISE_EVENTS", "RISE_SPEED_KMH", "MEAN_U_MAX", "MEAN_STROKE_MAX_M", "rise_scenario",
           "rise_response", "level_cost", "cost_summary"]

#: Speed of the rise drives [km/h] (10 m/s), on a class A road, seed 0.
RISE_SPEED_KMH = 36.0
#: label -> (event, (t0, t1) [s] the window the mean is taken over). Steps at 50 m (t = 5 s):
#: the 5 s from 4 s after the step; the grade: 6 % from 100 m (t = 10 s) on, the 5 s after it
#: has been held for 20 s.
RISE_EVENTS = {
    "step 5 cm": (Step(at_m=50.0, height_m=0.05), (9.0, 14.0)),
    "step 10 cm": (Step(at_m=50.0, height_m=0.10), (9.0, 14.0)),
    "grade 6 %": (Grade(at_m=50.0, percent=6.0, length_m=350.0, ramp_m=50.0), (30.0, 35.0)),
}
#: The limits a controller must meet in the window: |mean u| [-] and |mean stroke| [m].
MEAN_U_MAX, MEAN_STROKE_MAX_M = 0.03, 0.002


def rise_scenario(controller: str, label: str, **kw) -> Scenario:
    """The drive of rise ``label`` (:data:`RISE_EVENTS`) under ``controller``; ``kw`` are
    further :class:`~seat_study.engine.Scenario` fields (``level_corner_hz``)."""
    event, (_t0, t1) = RISE_EVENTS[label]
    return Scenario(road_class="A", speed_kmh=RISE_SPEED_KMH, distance_m=None,
                    duration_s=t1 + 1.0, seed=0, controller=controller, road_events=(event,),
                    **kw)


def _means(x: np.ndarray, u: np.ndarray, dt_s: float, window) -> tuple[float, float]:
    sl = slice(int(round(window[0] / dt_s)), int(round(window[1] / dt_s)))
    return float(np.mean(u[sl])), float(np.mean(x[sl, 0] - x[sl, 2]))


def rise_response(controller: str, label: str, *, estimator: str = "none",
                  **kw) -> tuple[float, float]:
    """(mean u [-], mean stroke z1 - z2 [m]) over the window of rise ``label`` for
    ``controller``, on the full state (``estimator`` "none") or on the controller node's
    Kalman estimate ("kalman", noise-free sensors as the simulator publishes them)."""
    sc = rise_scenario(controller, label, **kw)
    window = RISE_EVENTS[label][1]
    if estimator == "kalman":
        from .estimation import estimated_drive
        tr = estimated_drive(sc)
        return _means(tr.x, tr.u, sc.dt_s, window)
    r = run_scenario(sc)
    return _means(r.trajectory.x, r.trajectory.u, sc.dt_s, window)


def level_cost(controllers: Sequence[str], seeds: Iterable[int] = range(5),
               distance_m: float = 250.0, corner_hz: float | None = None,
               progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Each controller on the paper's 14 scenarios x ``seeds`` with the level reference off
    and at ``corner_hz`` (None = the default): one row per drive pair with ``aw_off``,
    ``aw_on`` [m/s^2], ``stroke_max_off/on`` [m], ``u_max_off/on`` [-]."""
    seeds = list(seeds)
    rows: list[dict] = []
    total, done = len(controllers) * len(PAPER_SCENARIOS) * len(seeds), 0
    for name in controllers:
        for cls, v in PAPER_SCENARIOS:
            for seed in seeds:
                sc = Scenario(road_class=cls, speed_kmh=v, distance_m=distance_m, seed=seed,
                              controller=name)
                z = road_samples(sc)
                row = {"controller": name, "road_class": cls, "speed_kmh": float(v),
                       "seed": int(seed)}
                for tag, corner in (("off", 0.0), ("on", corner_hz)):
                    r = run_scenario(replace(sc, level_corner_hz=corner), z)
                    x = r.trajectory.x
                    row[f"aw_{tag}"] = float(r.metrics.aw_rms)
                    row[f"stroke_max_{tag}"] = float(np.max(np.abs(x[:, 0] - x[:, 2])))
                    row[f"u_max_{tag}"] = float(np.max(np.abs(r.trajectory.u)))
                rows.append(row)
                done += 1
                if progress is not None:
                    progress(done, total)
    return rows


def cost_summary(rows: list[dict]) -> dict[str, dict]:
    """Per controller: the a_w change with the reference on [%] (mean over drives, and the
    per-scenario means' lowest and highest), and the change of the peak stroke and the peak
    command [%] (mean over drives)."""
    out: dict[str, dict] = {}
    for name in dict.fromkeys(r["controller"] for r in rows):
        rs = [r for r in rows if r["controller"] == name]
        d_aw = np.array([r["aw_on"] / r["aw_off"] - 1.0 for r in rs])
        per_sc: dict[tuple, list[float]] = {}
        for r, d in zip(rs, d_aw):
            per_sc.setdefault((r["road_class"], r["speed_kmh"]), []).append(d)
        sc_means = np.array([np.mean(v) for v in per_sc.values()])
        out[name] = {
            "aw_change_pct": 100.0 * float(np.mean(d_aw)),
            "aw_change_scenario_min_pct": 100.0 * float(sc_means.min()),
            "aw_change_scenario_max_pct": 100.0 * float(sc_means.max()),
            "stroke_max_change_pct": 100.0 * float(np.mean(
                [r["stroke_max_on"] / r["stroke_max_off"] - 1.0 for r in rs])),
            "u_max_change_pct": 100.0 * float(np.mean(
                [r["u_max_on"] / r["u_max_off"] - 1.0 for r in rs])),
            "drives": len(rs),
        }
    return out

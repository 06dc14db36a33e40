"""Run the study: the 14 (class, speed) scenarios passive and active over seeds, the seat-wear
sweep (k1 and c1 at 50-100 %, Fig. 13) and the driver-mass sweep (Fig. 14, seat 20 kg).

The controller of the sweeps is designed on the nominal Table 1 plant and applied to the
changed plant: that is the robustness question the paper asks.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from road_profile.iso8608 import road_class
from seat_sim.params import TABLE1

from .engine import PAPER_SCENARIOS, RunResult, Scenario, run_scenario
from .errors import StudyError

__all__ = ["StudyConfig", "StudyResult", "run_study", "FIGURE_SCENARIOS", "WEAR_FACTORS",
           "DRIVER_MASSES_KG", "SEAT_MASS_KG"]

#: Scenarios of the robustness figures (13, 14) and the time-series figures.
FIGURE_SCENARIOS = (("A", 120), ("B", 100), ("C", 80), ("D", 60))
WEAR_FACTORS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
SEAT_MASS_KG = 20.0
DRIVER_MASSES_KG = (50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0)


@dataclass
class StudyConfig:
    """Options of ``seatstack study`` (distance [m], speeds [km/h])."""

    classes: tuple[str, ...] = ("A", "B", "C", "D")
    speeds: tuple[float, ...] | None = None          # None = the paper's speeds per class
    seeds: tuple[int, ...] = (0,)
    distance_m: float = 250.0
    controller: str = "lqr"
    sweeps: bool = True
    estimator: str = "none"

    def scenarios(self) -> list[tuple[str, float]]:
        for c in self.classes:
            road_class(c)  # RoadError naming an unknown class
        if self.speeds is not None:
            for v in self.speeds:
                if not (np.isfinite(v) and v > 0):
                    raise StudyError(f"--speeds must be > 0 km/h, got {v!r}")
            return [(c, float(v)) for c in self.classes for v in self.speeds]
        out = [(c, float(v)) for c, v in PAPER_SCENARIOS if c in self.classes]
        extra = [c for c in self.classes if c not in "ABCD"]
        out += [(c, float(v)) for c in extra for v in (40, 60, 80, 100, 120)]
        return out


@dataclass
class StudyResult:
    config: StudyConfig
    runs: list[dict] = field(default_factory=list)
    wear: list[dict] = field(default_factory=list)
    mass: list[dict] = field(default_factory=list)
    examples: dict[tuple[str, float, str], RunResult] = field(default_factory=dict)

    def aggregate(self) -> list[dict]:
        """Per (class, speed, suspension) over the seeds: mean and standard deviation of
        aw_rms, the extremes of the others, and the seeds whose wheel left the road."""
        groups: dict[tuple, list[dict]] = {}
        for r in self.runs:
            groups.setdefault((r["road_class"], r["speed_kmh"], r["suspension"]), []).append(r)
        out = []
        for (c, v, s), rs in groups.items():
            aw = np.array([r["aw_rms"] for r in rs])
            out.append({"road_class": c, "speed_kmh": v, "suspension": s,
                        "controller": rs[0]["controller"], "n_seeds": len(rs),
                        "aw_rms_mean": float(aw.mean()),
                        "aw_rms_std": float(aw.std(ddof=1)) if len(rs) > 1 else 0.0,
                        "z1_rms_mean": float(np.mean([r["z1_rms"] for r in rs])),
                        "z1dot_rms_mean": float(np.mean([r["z1dot_rms"] for r in rs])),
                        "u_max_abs_max": float(max(r["u_max_abs"] for r in rs)),
                        "fa_max_abs_max": float(max(r["fa_max_abs"] for r in rs)),
                        "tyre_force_min": float(min(r["tyre_force_min"] for r in rs)),
                        "tyre_off_road_s_max": float(max(r["tyre_off_road_s"] for r in rs)),
                        "tyre_off_road_fraction_max": float(max(
                            r["tyre_off_road_fraction"] for r in rs)),
                        "seeds_off_road": sum(r["tyre_off_road_s"] > 0 for r in rs)})
        return out


def run_study(cfg: StudyConfig, progress: Callable[[int, int, str], None] | None = None
              ) -> StudyResult:
    """Run every simulation of the study; ``progress(done, total, label)`` is called per run."""
    from seat_control.controllers import CONTROLLERS
    if cfg.controller not in CONTROLLERS or cfg.controller == "passive":
        active = [c for c in CONTROLLERS if c != "passive"]
        raise StudyError(f"--controller must be one of {', '.join(active)}, "
                             f"got {cfg.controller!r}")
    if not (np.isfinite(cfg.distance_m) and cfg.distance_m > 0):
        raise StudyError(f"--distance must be > 0 m, got {cfg.distance_m!r}")
    for s in cfg.seeds:
        if int(s) != s or s < 0:
            raise StudyError(f"--seeds must be integers >= 0, got {s!r}")
    scen = cfg.scenarios()
    fig = [(c, float(v)) for c, v in FIGURE_SCENARIOS if c in cfg.classes]
    n_main = len(scen) * len(cfg.seeds) * 2
    n_sweep = (len(fig) * (len(WEAR_FACTORS) + len(DRIVER_MASSES_KG)) * 2 * len(cfg.seeds)
               if cfg.sweeps else 0)
    total, done = n_main + n_sweep, 0
    res = StudyResult(cfg)
    controllers = ("passive", cfg.controller)

    def tick(label: str) -> None:
        nonlocal done
        done += 1
        if progress:
            progress(done, total, label)

    for cls, v in scen:
        for seed in cfg.seeds:
            for ctrl in controllers:
                sc = Scenario(road_class=cls, speed_kmh=v, distance_m=cfg.distance_m, seed=seed,
                              controller=ctrl)
                r = run_scenario(sc)
                res.runs.append(r.summary)
                if seed == cfg.seeds[0]:
                    res.examples[(cls, v, r.summary["suspension"])] = r
                tick(f"{cls} {v:g} km/h {ctrl} seed {seed}")
    if cfg.sweeps:
        for cls, v in fig:
            for seed in cfg.seeds:
                for f in WEAR_FACTORS:
                    plant = TABLE1.with_(k1=TABLE1.k1 * f, c1=TABLE1.c1 * f)
                    for ctrl in controllers:
                        sc = Scenario(road_class=cls, speed_kmh=v, distance_m=cfg.distance_m,
                                      seed=seed, controller=ctrl, plant=plant, design=TABLE1)
                        s = dict(run_scenario(sc).summary, wear_factor=f, k1=plant.k1,
                                 c1=plant.c1)
                        res.wear.append(s)
                        tick(f"wear {f:.0%} {cls} {v:g} {ctrl}")
                for mass in DRIVER_MASSES_KG:
                    plant = TABLE1.with_(m1=SEAT_MASS_KG + mass)
                    for ctrl in controllers:
                        sc = Scenario(road_class=cls, speed_kmh=v, distance_m=cfg.distance_m,
                                      seed=seed, controller=ctrl, plant=plant, design=TABLE1)
                        s = dict(run_scenario(sc).summary, driver_mass_kg=mass, m1=plant.m1)
                        res.mass.append(s)
                        tick(f"mass {mass:g} kg {cls} {v:g} {ctrl}")
    return res

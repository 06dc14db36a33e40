"""The drives of ``seatstack study --compare`` (no ROS): its scenarios (the paper's random
roads, a round-top hump on a new and on a worn seat) and one drive of a controller on one of
them. :mod:`.compare` runs and tabulates them, :mod:`.compare_figures` plots them."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from road_profile.events import SpeedHump
from seat_sim.params import TABLE1

from .engine import PAPER_SCENARIOS, Scenario, road_samples, run_scenario

__all__ = ["CompareScenario", "compare_scenarios", "drive", "controllers_of",
           "HUMP_HEIGHTS_M", "HUMP_SPEEDS_KMH", "HUMP_LENGTH_M", "HUMP_AT_M", "HUMP_ROAD_M",
           "WORN_FACTOR", "STROKE_LIMIT_M"]

HUMP_HEIGHTS_M = (0.05, 0.075, 0.1)
HUMP_SPEEDS_KMH = (20.0, 30.0, 40.0)
HUMP_LENGTH_M = 3.7
HUMP_AT_M = 40.0
HUMP_ROAD_M = 80.0
#: k1 and c1 of the worn seat, as a fraction of Table 1's.
WORN_FACTOR = 0.8
STROKE_LIMIT_M = 0.05
@dataclass(frozen=True)
class CompareScenario:
    """One drive of the comparison: ``kind`` "random", "hump" or "hump-worn"."""

    kind: str
    road_class: str
    speed_kmh: float
    distance_m: float
    seed: int = 0
    hump_height_m: float | None = None

    @property
    def worn(self) -> bool:
        return self.kind == "hump-worn"

    def scenario(self, controller: str) -> Scenario:
        plant = (TABLE1.with_(k1=TABLE1.k1 * WORN_FACTOR, c1=TABLE1.c1 * WORN_FACTOR)
                 if self.worn else TABLE1)
        events = () if self.hump_height_m is None else (SpeedHump(
            profile="circular", height_m=self.hump_height_m, length_m=HUMP_LENGTH_M,
            at_m=HUMP_AT_M),)
        return Scenario(road_class=self.road_class, speed_kmh=self.speed_kmh,
                        distance_m=self.distance_m, seed=self.seed, controller=controller,
                        plant=plant, design=TABLE1, road_events=events,
                        stroke_limit_m=STROKE_LIMIT_M)

    def event_window_s(self) -> tuple[float, float] | None:
        """(start, end) [s] of the hump's shock: the wheel on it, then 2 s after."""
        if self.hump_height_m is None:
            return None
        v = self.speed_kmh / 3.6
        return HUMP_AT_M / v, (HUMP_AT_M + HUMP_LENGTH_M) / v + 2.0


def compare_scenarios(seeds: Sequence[int] = (0,), distance_m: float = 250.0,
                      sets: Sequence[str] = ("random", "hump", "hump-worn")
                      ) -> list[CompareScenario]:
    """The drives of the comparison (see the module docstring)."""
    out: list[CompareScenario] = []
    for seed in seeds:
        if "random" in sets:
            out += [CompareScenario("random", c, float(v), float(distance_m), int(seed))
                    for c, v in PAPER_SCENARIOS]
        for kind in ("hump", "hump-worn"):
            if kind in sets:
                out += [CompareScenario(kind, "B", v, HUMP_ROAD_M, int(seed), h)
                        for h in HUMP_HEIGHTS_M for v in HUMP_SPEEDS_KMH]
    return out


def drive(cs: CompareScenario, controller: str):
    """(x (n, 7), u (n,), accel (n,), zeta (n,), plant) of one drive."""
    sc = cs.scenario(controller if controller != "lqg" else "passive")
    if controller != "lqg":
        r = run_scenario(sc)
        t = r.trajectory
        return t.x, t.u, t.accel, t.zeta, sc.plant
    from .estimation import lqg_drive
    zeta = road_samples(sc)
    tr = lqg_drive(sc, zeta)
    return tr.x, tr.u, tr.accel, zeta, sc.plant


def controllers_of(rows) -> list[str]:
    """The controllers of ``rows``, in order of first appearance."""
    seen: list[str] = []
    for r in rows:
        if r["controller"] not in seen:
            seen.append(r["controller"])
    return seen

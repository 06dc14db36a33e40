"""``seatstack study --monte-carlo N``: the drawn scenarios (what varies, and within what).

A Monte Carlo scenario (:class:`McDraw`) is one drive with its own driver, seat wear, speed,
road class and road: the paper's study (section 3) and its robustness sweeps (section 3.4)
asked one question at a time; here they all vary at once. The ranges (:class:`McRanges`)
default to the paper's own:

- **road class**: A, B, C, D (Table 3), equally likely;
- **speed** [km/h]: uniform over the range the paper drives on that class (section 3:
  A 40-120, B 40-100, C 40-80, D 40-60; any other ISO class 40-120, as the study);
- **driver mass** [kg]: uniform 50-120 (the study's driver-mass sweep, Fig. 14, on a 20 kg
  seat: m1 = 20 kg + the driver);
- **seat wear**: k1 and c1 each at a factor drawn uniformly in 0.5-1.0 of Table 1's,
  independently (the wear sweep, Fig. 13, takes both down together to 50 %; drawn apart, a
  seat may lose its damping faster than its spring);
- **road seed**: the phases of the ISO 8608 road, an integer in [0, 2**31).

The values are rounded (speed to 0.1 km/h, mass to 0.1 kg, wear factors to 0.001), so a
row of the results is enough to drive the scenario again by hand.

Every controller is designed on the nominal Table 1 plant and drives the drawn one (the
robustness question of the paper, as the study's sweeps ask it).

Reproducibility: scenario ``i`` of seed ``s`` is drawn from its own generator,
``numpy.random.default_rng(SeedSequence(s).spawn(n)[i])``. The draw happens once, in the
client, before any job starts; so it does not depend on the backend, the number of workers
or the order the jobs finish in, and a larger N keeps the first scenarios and adds new ones.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from road_profile.errors import RoadError
from road_profile.iso8608 import road_class as _road_class
from seat_sim.params import TABLE1, BusSeatParams

from .errors import StudyError
from .runner import DRIVER_MASSES_KG, SEAT_MASS_KG, WEAR_FACTORS

__all__ = ["PARAMETERS", "McRanges", "McDraw", "draw_scenarios", "parse_range",
           "PAPER_SPEED_RANGES_KMH",
           "DEFAULT_RANGES", "ROAD_SEED_MAX"]

#: The drawn parameters of a scenario beside the class: (key, label with unit).
PARAMETERS = (("speed_kmh", "speed [km/h]"), ("driver_mass_kg", "driver mass [kg]"),
              ("k1_factor", "k1 wear factor [-]"), ("c1_factor", "c1 wear factor [-]"))

#: The speeds the paper drives on each class (section 3), as (lowest, highest) [km/h].
PAPER_SPEED_RANGES_KMH = {"A": (40.0, 120.0), "B": (40.0, 100.0), "C": (40.0, 80.0),
                          "D": (40.0, 60.0)}
#: Speed range [km/h] of a class the paper does not drive (ISO-A .. ISO-H), as the study.
OTHER_SPEED_RANGE_KMH = (40.0, 120.0)
#: Road seeds are drawn in [0, ROAD_SEED_MAX).
ROAD_SEED_MAX = 2 ** 31


@dataclass(frozen=True)
class McRanges:
    """What a Monte Carlo scenario draws from (every draw uniform).

    classes : road classes, equally likely (paper "A".."D" or "ISO-A".."ISO-H").
    driver_mass_kg : (low, high) driver mass [kg]; the seat adds :data:`SEAT_MASS_KG`.
    wear : (low, high) factor on Table 1's k1 and on its c1 [-], drawn independently.
    speed_kmh : (low, high) [km/h] for every class, or None: the paper's range per class
        (:data:`PAPER_SPEED_RANGES_KMH`).
    """

    classes: tuple[str, ...] = ("A", "B", "C", "D")
    driver_mass_kg: tuple[float, float] = (min(DRIVER_MASSES_KG), max(DRIVER_MASSES_KG))
    wear: tuple[float, float] = (min(WEAR_FACTORS), max(WEAR_FACTORS))
    speed_kmh: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not self.classes:
            raise StudyError("--classes: name at least one road class, e.g. A,B,C,D")
        try:
            names = tuple(_road_class(c).name for c in self.classes)
        except RoadError as exc:
            raise StudyError(f"--classes: {exc}") from None
        object.__setattr__(self, "classes", names)
        _check_range("--mc-mass", self.driver_mass_kg, "kg", low_exclusive=0.0)
        _check_range("--mc-wear", self.wear, "", low_exclusive=0.0)
        if self.speed_kmh is not None:
            _check_range("--mc-speed", self.speed_kmh, "km/h", low_exclusive=0.0)

    def speed_range_kmh(self, cls: str) -> tuple[float, float]:
        """(low, high) speed [km/h] drawn on class ``cls``."""
        if self.speed_kmh is not None:
            return self.speed_kmh
        return PAPER_SPEED_RANGES_KMH.get(cls, OTHER_SPEED_RANGE_KMH)

    def max_speed_kmh(self) -> float:
        """The highest speed any class may draw [km/h]."""
        return max(self.speed_range_kmh(c)[1] for c in self.classes)

    def as_dict(self) -> dict:
        """JSON-ready, with the speed range of every class spelled out."""
        d = asdict(self)
        d["speed_kmh_per_class"] = {c: list(self.speed_range_kmh(c)) for c in self.classes}
        return d


def _check_range(option: str, rng: tuple[float, float], unit: str, *,
                 low_exclusive: float) -> None:
    lo, hi = rng
    unit = f" {unit}" if unit else ""
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (lo, hi)):
        raise StudyError(f"{option}: bounds must be finite numbers, got {lo!r}:{hi!r}")
    if lo <= low_exclusive:
        raise StudyError(f"{option}: the low bound must be > {low_exclusive:g}{unit}, "
                             f"got {lo:g}")
    if hi < lo:
        raise StudyError(f"{option}: the high bound {hi:g} is below the low bound {lo:g}")


#: The paper's ranges (the module docstring).
DEFAULT_RANGES = McRanges()


def parse_range(option: str, text: str) -> tuple[float, float]:
    """``"50:120"`` -> (50.0, 120.0); ``"80"`` -> (80.0, 80.0) (held fixed). One-line error
    naming ``option`` otherwise (the bounds' meaning is checked by :class:`McRanges`)."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            v = float(parts[0])
            return v, v
        if len(parts) == 2:
            return float(parts[0]), float(parts[1])
    except ValueError:
        pass
    raise StudyError(f"{option}: expected LOW:HIGH (or one value), got {text!r}")


@dataclass(frozen=True)
class McDraw:
    """One drawn scenario (SI, speed in km/h).

    index : its place in the draw (0-based); road_class : ISO 8608 class name;
    speed_kmh : bus speed [km/h]; driver_mass_kg : the driver [kg] (m1 = seat + driver);
    k1_factor, c1_factor : seat spring and damper as a fraction of Table 1's [-];
    road_seed : seed of the road's phases.
    """

    index: int
    road_class: str
    speed_kmh: float
    driver_mass_kg: float
    k1_factor: float
    c1_factor: float
    road_seed: int

    @property
    def name(self) -> str:
        return f"mc{self.index:04d}"

    def plant(self) -> BusSeatParams:
        """The drawn plant: Table 1 with m1 = seat + driver [kg], k1 [N/m] and c1 [N s/m]
        scaled by the wear factors."""
        return TABLE1.with_(m1=SEAT_MASS_KG + self.driver_mass_kg,
                            k1=TABLE1.k1 * self.k1_factor, c1=TABLE1.c1 * self.c1_factor)

    def as_dict(self) -> dict:
        p = self.plant()
        return {"scenario": self.name, **asdict(self), "m1_kg": p.m1, "k1_n_m": p.k1,
                "c1_n_s_m": p.c1}


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float], digits: int) -> float:
    lo, hi = lo_hi
    return float(round(rng.uniform(lo, hi), digits)) if hi > lo else float(lo)


def _draw_one(i: int, rng: np.random.Generator, ranges: McRanges) -> McDraw:
    cls = ranges.classes[int(rng.integers(len(ranges.classes)))]
    return McDraw(index=i, road_class=cls,
                  speed_kmh=_uniform(rng, ranges.speed_range_kmh(cls), 1),
                  driver_mass_kg=_uniform(rng, ranges.driver_mass_kg, 1),
                  k1_factor=_uniform(rng, ranges.wear, 3),
                  c1_factor=_uniform(rng, ranges.wear, 3),
                  road_seed=int(rng.integers(ROAD_SEED_MAX)))


def draw_scenarios(n: int, seed: int = 0, ranges: McRanges = DEFAULT_RANGES) -> list[McDraw]:
    """Draw ``n`` scenarios from ``seed`` within ``ranges`` (see the module docstring).

    Raises StudyError for n < 1 or a seed that is not an integer >= 0.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise StudyError(f"--monte-carlo: give at least 1 scenario, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise StudyError(f"--seed must be an integer >= 0, got {seed!r}")
    children = np.random.SeedSequence(int(seed)).spawn(int(n))
    return [_draw_one(i, np.random.default_rng(ss), ranges) for i, ss in enumerate(children)]

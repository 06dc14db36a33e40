"""Long terrain features on top of a road: a grade and a hill (no ROS).

Unlike a hump or a step, these change the road's level by metres, slowly: they are what a
measured profile of a real route carries, and what a controller must not push against.

* :class:`Grade` of ``percent`` % over ``length_m``: the slope rises linearly from 0 to
  ``g = percent / 100`` over ``ramp_m`` (a parabolic vertical curve, the shape road design
  uses), holds, and falls back to 0 over the last ``ramp_m``; the road then stays
  ``g (length_m - ramp_m)`` higher. With ``s = x - at_m``::

      z = g s^2 / (2 r)                      0 <= s < r
      z = g (s - r / 2)                      r <= s < L - r
      z = g (L - r) - g (L - s)^2 / (2 r)    L - r <= s < L
      z = g (L - r)                          s >= L

* :class:`Hill` of height ``height_m`` (signed: < 0 a valley) over ``length_m``: the raised
  cosine ``z = h (1 - cos(2 pi s / L)) / 2``, level again after it; its steepest grade is
  ``pi |h| / L``.

Both are checked for plausibility by their grade: at most :data:`MAX_GRADE_PCT` %. Text specs
(:mod:`.events`)::

    grade:pct=P[,len=L][,r=R]@AT     grade:pct=6@200,len=300    grade:pct=-4,len=500,r=80@0
    hill:h=H,l=L@AT                  hill:h=12,l=600@100
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .checks import length as _length
from .checks import number as _number
from .checks import set_fields as _set
from .errors import RoadError

__all__ = ["Grade", "Hill", "MAX_GRADE_PCT", "GRADE_DEFAULT_RAMP_M", "GRADE_DEFAULT_LENGTH_M",
           "raised_cosine"]

#: Steepest plausible grade [%]: the steepest public streets are about 35 %, bus routes
#: rarely exceed 12 %; a larger value is a unit error (a fraction read as per cent, or mm).
MAX_GRADE_PCT = 35.0
#: Default length of each vertical curve of a grade [m] (a sag or crest curve of a 6 % grade
#: change at 50-60 km/h is 60-110 m long in road design).
GRADE_DEFAULT_RAMP_M = 50.0
#: Default length of a grade, ramps included [m].
GRADE_DEFAULT_LENGTH_M = 300.0

_TWO_PI = 2.0 * math.pi


def raised_cosine(s: np.ndarray, length_m: float) -> np.ndarray:
    """``(1 - cos(2 pi s / L)) / 2`` [-]: 0 at both ends with zero slope, 1 at s = L/2."""
    return 0.5 * (1.0 - np.cos((_TWO_PI / length_m) * s))


@dataclass(frozen=True, kw_only=True)
class Grade:
    """A grade: the road climbs (or, with a negative ``percent``, descends) for good.

    Parameters
    ----------
    at_m : float
        Distance where the slope starts to change [m], finite.
    percent : float
        Grade [%], nonzero, ``|percent| <= MAX_GRADE_PCT``; > 0 uphill.
    length_m : float, optional
        Length of the whole grade, both vertical curves included [m], > 0. Default 300.
    ramp_m : float, optional
        Length of each vertical curve [m], ``0 <= ramp_m <= length_m / 2`` (0: a kink).
        Default 50.

    Raises
    ------
    RoadError
        One line naming the bad field and its value.
    """

    at_m: float
    percent: float
    length_m: float = GRADE_DEFAULT_LENGTH_M
    ramp_m: float = GRADE_DEFAULT_RAMP_M

    def __post_init__(self) -> None:
        c = "Grade"
        pct = _number(c, "percent", self.percent, "%")
        if pct == 0.0 or abs(pct) > MAX_GRADE_PCT:
            raise RoadError(f"Grade.percent must be nonzero and within +-{MAX_GRADE_PCT:g} % "
                            f"(is it a fraction, or in per mille?), got {self.percent!r}")
        length = _length(c, "length_m", self.length_m)
        ramp = _number(c, "ramp_m", self.ramp_m)
        if not 0.0 <= ramp <= length / 2.0:
            raise RoadError(f"Grade.ramp_m must be >= 0 m and <= length_m / 2 = "
                            f"{length / 2.0!r} m, got {self.ramp_m!r}")
        _set(self, at_m=_number(c, "at_m", self.at_m), percent=pct, length_m=length,
             ramp_m=ramp)

    @property
    def end_m(self) -> float:
        """Distance where the slope is 0 again, ``at_m + length_m`` [m]."""
        return self.at_m + self.length_m

    @property
    def rise_m(self) -> float:
        """Level gained over the grade, ``g (length_m - ramp_m)`` [m] (signed)."""
        return self.percent / 100.0 * (self.length_m - self.ramp_m)

    def elevation_m(self, x_m: np.ndarray | float) -> np.ndarray:
        """Elevation added by the grade at distances ``x_m`` [m] (same shape, float64)."""
        x = np.asarray(x_m, dtype=np.float64)
        g, L, r = self.percent / 100.0, self.length_m, self.ramp_m
        s = np.clip(x - self.at_m, 0.0, L)
        z = g * (s - 0.5 * r)                                 # the straight part
        if r > 0.0:
            z = np.where(s < r, g * s * s / (2.0 * r), z)
            tail = L - s
            z = np.where(s > L - r, g * (L - r) - g * tail * tail / (2.0 * r), z)
        return np.where(x - self.at_m <= 0.0, 0.0, z)


@dataclass(frozen=True, kw_only=True)
class Hill:
    """A hill (or, with a negative ``height_m``, a valley): a raised cosine of the level.

    Parameters
    ----------
    at_m : float
        Distance where the hill starts [m], finite.
    height_m : float
        Height of the top above the road [m], nonzero (< 0: a valley).
    length_m : float
        Length of the hill [m], > 0; its steepest grade ``pi |h| / L`` must not exceed
        ``MAX_GRADE_PCT`` %.

    Raises
    ------
    RoadError
        One line naming the bad field and its value.
    """

    at_m: float
    height_m: float
    length_m: float

    def __post_init__(self) -> None:
        c = "Hill"
        h = _number(c, "height_m", self.height_m)
        if h == 0.0:
            raise RoadError(f"Hill.height_m must be a finite nonzero number in m, got "
                            f"{self.height_m!r}")
        length = _length(c, "length_m", self.length_m)
        steepest = 100.0 * math.pi * abs(h) / length
        if steepest > MAX_GRADE_PCT:
            raise RoadError(f"Hill of height_m {self.height_m!r} over length_m "
                            f"{self.length_m!r} is {steepest:.3g} % steep at its steepest, "
                            f"beyond the plausibility limit {MAX_GRADE_PCT:g} % (is it in mm?)")
        _set(self, at_m=_number(c, "at_m", self.at_m), height_m=h, length_m=length)

    @property
    def end_m(self) -> float:
        """Distance where the hill ends, ``at_m + length_m`` [m]."""
        return self.at_m + self.length_m

    @property
    def steepest_pct(self) -> float:
        """Steepest grade of the hill, ``100 pi |h| / L`` [%]."""
        return 100.0 * math.pi * abs(self.height_m) / self.length_m

    def elevation_m(self, x_m: np.ndarray | float) -> np.ndarray:
        """Elevation added by the hill at distances ``x_m`` [m] (same shape, float64)."""
        x = np.asarray(x_m, dtype=np.float64)
        out = np.zeros(x.shape)
        s = x - self.at_m
        inside = (s > 0.0) & (s < self.length_m)
        out[inside] = self.height_m * raised_cosine(s[inside], self.length_m)
        return out

"""Grades and hills (road_profile.terrain): shapes against an independent integration of
their slope, the text specs, the plausibility checks, and both in a road."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from road_profile.errors import RoadError
from road_profile.events import format_event, parse_event
from road_profile.synthesis import RoadSpec, SyntheticRoad
from road_profile.terrain import MAX_GRADE_PCT, Grade, Hill


def _slope_of_grade(s: np.ndarray, g: float, L: float, r: float) -> np.ndarray:
    """The grade's slope [-] as the road designer draws it: a trapezoid in s."""
    return g * np.clip(np.minimum(s / r, (L - s) / r), 0.0, 1.0) * ((s > 0) & (s < L))


@pytest.mark.parametrize("pct,L,r", [(6.0, 300.0, 50.0), (-4.0, 500.0, 80.0),
                                     (10.0, 120.0, 60.0)])
def test_grade_is_the_integral_of_its_trapezoidal_slope(pct, L, r):
    ev = Grade(at_m=200.0, percent=pct, length_m=L, ramp_m=r)
    x = np.linspace(0.0, 200.0 + L + 100.0, 200_001)
    want = cumulative_trapezoid(_slope_of_grade(x - 200.0, pct / 100.0, L, r), x, initial=0)
    np.testing.assert_allclose(ev.elevation_m(x), want, atol=1e-6)
    assert ev.rise_m == pytest.approx(want[-1], abs=1e-6)
    assert ev.elevation_m(x[-1]) == pytest.approx(pct / 100.0 * (L - r))


def test_grade_without_ramps_is_a_kink():
    ev = Grade(at_m=0.0, percent=5.0, length_m=100.0, ramp_m=0.0)
    assert ev.elevation_m([-1.0, 0.0, 50.0, 100.0, 150.0]).tolist() == [0, 0, 2.5, 5.0, 5.0]


def test_hill_is_a_raised_cosine_with_its_steepest_grade():
    ev = Hill(at_m=100.0, height_m=12.0, length_m=600.0)
    x = np.linspace(0.0, 800.0, 160_001)
    z = ev.elevation_m(x)
    assert z.max() == pytest.approx(12.0) and x[np.argmax(z)] == pytest.approx(400.0)
    assert z[0] == 0.0 and z[-1] == 0.0
    assert 100.0 * np.max(np.abs(np.gradient(z, x))) == pytest.approx(ev.steepest_pct, rel=1e-6)
    assert ev.steepest_pct == pytest.approx(100.0 * math.pi * 12.0 / 600.0)
    valley = Hill(at_m=0.0, height_m=-3.0, length_m=200.0)
    assert valley.elevation_m(100.0) == pytest.approx(-3.0)


@pytest.mark.parametrize("spec,want", [
    ("grade:pct=6@200,len=300", Grade(at_m=200, percent=6, length_m=300)),
    ("grade:pct=6,len=300@200", Grade(at_m=200, percent=6, length_m=300)),
    ("GRADE: pct = -4 , r=80, len=500 @ 0", Grade(at_m=0, percent=-4, length_m=500, ramp_m=80)),
    ("grade:pct=3@10", Grade(at_m=10, percent=3)),
    ("hill:h=12,l=600@100", Hill(at_m=100, height_m=12, length_m=600)),
    ("hill:h=-2@5,l=100", Hill(at_m=5, height_m=-2, length_m=100)),
])
def test_specs_parse_and_round_trip(spec, want):
    ev = parse_event(spec)
    assert ev == want
    assert parse_event(format_event(ev)) == ev


@pytest.mark.parametrize("spec,match", [
    ("grade:pct=60@0", r"Grade\.percent must be nonzero and within \+-35 %"),
    ("grade:pct=0.06@0,len=10,r=20", r"Grade\.ramp_m must be >= 0 m and <= length_m / 2"),
    ("grade:pct=0@0", r"Grade\.percent must be nonzero"),
    ("grade:len=300@0", r"missing pct= \(percent\)"),
    ("grade:pct=6,l=300@0", r"unknown key 'l' for a grade \(keys: pct \(percent\), len"),
    ("hill:h=100,l=100@0", r"Hill of height_m 100\.0 over length_m 100\.0 is 314 % steep"),
    ("hill:h=0,l=100@0", r"Hill\.height_m must be a finite nonzero number"),
    ("hill:h=3@0", r"missing l= \(length_m\)"),
    ("grade:pct=6@x,len=3", r"start distance 'x' after '@' is not a number"),
])
def test_bad_specs_are_one_line(spec, match):
    with pytest.raises(RoadError, match=match) as e:
        parse_event(spec)
    assert "\n" not in str(e.value) and str(e.value).startswith(f"road event {spec.strip()!r}")


def test_a_synthetic_road_carries_its_grade():
    flat = SyntheticRoad(RoadSpec(road_class="A", seed=1))
    up = SyntheticRoad(RoadSpec(road_class="A", seed=1, events=(parse_event(
        "grade:pct=6@200,len=300"),)))
    x = np.linspace(0.0, 1000.0, 5001)
    np.testing.assert_allclose(up.elevation_m(x) - flat.elevation_m(x),
                               Grade(at_m=200, percent=6, length_m=300).elevation_m(x),
                               atol=1e-12)
    assert MAX_GRADE_PCT == 35.0

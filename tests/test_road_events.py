"""Road events (road_profile.events): speed humps, potholes and steps on top of a road.

The shapes are checked against plane geometry written here, not against the module's
formulas: the crown and the ends of a hump, the radius of the circle through three points of
a round-top hump, areas by numerical quadrature against the closed forms (a circular segment,
h L / 2 for a raised cosine, a trapezoid), plateau and ramps of a flat-top hump, the bottom of
a pothole, the level after a step. Then the text specs (round trip, one-line errors naming
the field or token), superposition on an ISO 8608 road and on a CSV road, chunked = whole
bit for bit, and the plumbing: RoadSpec, MeasuredRoad (``# event:`` lines), the road node's
parameter, the launcher's params and emulator command line, the emulator's option, the
offline engine's Scenario and the ``seatstack run`` option. No process is started.
"""
from __future__ import annotations

import argparse
import math
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

import road_profile as rp
from road_profile import (MeasuredRoad, Pothole, RoadError, RoadSpec, SpeedHump, Step,
                          SyntheticRoad, event_elevation, format_event, parse_event,
                          parse_events, road_time_series)

H, L = 0.075, 3.7          # a typical round-top hump [m]
AT = 100.0


def z_of(ev, x):
    return np.asarray(ev.elevation_m(np.asarray(x, dtype=float)), dtype=float)


def circumradius(p1, p2, p3) -> float:
    """Radius of the circle through three points: a b c / (4 area)."""
    a = math.dist(p2, p3)
    b = math.dist(p1, p3)
    c = math.dist(p1, p2)
    area = abs((p2[0] - p1[0]) * (p3[1] - p1[1]) - (p3[0] - p1[0]) * (p2[1] - p1[1])) / 2
    return a * b * c / (4.0 * area)


def area(ev, lo, hi) -> float:
    val, err = quad(lambda x: float(z_of(ev, x)), lo, hi, limit=200, epsabs=1e-14,
                    epsrel=1e-12)
    return val


# ======================================================================== hump shapes
class TestCircularHump:
    ev = SpeedHump(at_m=AT, profile="circular", height_m=H, length_m=L)

    def test_crown_at_the_midpoint_is_the_height_and_the_ends_are_zero(self):
        assert z_of(self.ev, AT + L / 2) == pytest.approx(H, abs=1e-15)
        np.testing.assert_array_equal(z_of(self.ev, [AT, AT + L, AT - 1.0, AT + L + 1.0,
                                                     AT - 1e-9, AT + L + 1e-9]), 0.0)
        # just inside: positive, and below the crown everywhere
        x = np.linspace(AT, AT + L, 10001)[1:-1]
        z = z_of(self.ev, x)
        assert np.all(z > 0) and np.all(z <= H)
        # symmetric about the crown
        np.testing.assert_allclose(z, z[::-1], rtol=0, atol=1e-14)  # x rounds at 1e-14 m

    def test_radius_from_three_points_is_the_closed_form(self):
        r_closed = (L**2 / 4 + H**2) / (2 * H)
        assert self.ev.radius_m == pytest.approx(r_closed, rel=1e-15)
        for s in [(0.05, 0.5, 0.95), (0.1, 0.3, 0.6), (0.2, 0.7, 0.8)]:
            pts = [(AT + f * L, float(z_of(self.ev, AT + f * L))) for f in s]
            assert circumradius(*pts) == pytest.approx(r_closed, rel=1e-8)
        # the end points (0, 0) and (L, 0) and the crown lie on that circle too
        pts = [(0.0, 0.0), (L / 2, H), (L, 0.0)]
        assert circumradius(*pts) == pytest.approx(r_closed, rel=1e-12)
        # every sample is at distance R from the centre (L/2, H - R)
        x = np.linspace(AT, AT + L, 501)
        d = np.hypot(x - (AT + L / 2), z_of(self.ev, x) - (H - r_closed))
        np.testing.assert_allclose(d, r_closed, rtol=1e-12)

    def test_area_is_the_circular_segment(self):
        r = (L**2 / 4 + H**2) / (2 * H)
        alpha = math.asin(L / 2 / r)                   # half the angle the chord subtends
        segment = r * r * alpha - (r - H) * (L / 2)    # sector - triangle
        assert area(self.ev, AT, AT + L) == pytest.approx(segment, rel=1e-10)
        # (close to the parabola's 2/3 h L for a flat arc, but not equal)
        assert segment == pytest.approx(2 / 3 * H * L, rel=1e-2)
        assert segment != pytest.approx(2 / 3 * H * L, rel=1e-5)

    def test_half_height_limit(self):
        semi = SpeedHump(at_m=0.0, profile="circular", height_m=0.5, length_m=1.0)
        assert semi.radius_m == pytest.approx(0.5)
        x = np.linspace(0, 1, 1001)
        np.testing.assert_allclose(z_of(semi, x), np.sqrt(np.maximum(0.25 - (x - 0.5)**2, 0)),
                                   atol=1e-12)


class TestSinusoidalHump:
    ev = SpeedHump(at_m=AT, profile="sinusoidal", height_m=0.1, length_m=L)

    def test_crown_ends_and_area(self):
        assert z_of(self.ev, AT + L / 2) == pytest.approx(0.1, abs=1e-16)
        np.testing.assert_array_equal(z_of(self.ev, [AT, AT + L, AT - 3, AT + L + 3]), 0.0)
        assert area(self.ev, AT, AT + L) == pytest.approx(0.1 * L / 2, rel=1e-12)

    def test_zero_slope_at_the_ends_and_the_crown(self):
        eps = 1e-6
        for x0 in (AT + eps, AT + L / 2, AT + L - eps):
            slope = (z_of(self.ev, x0 + eps) - z_of(self.ev, x0 - eps)) / (2 * eps)
            assert abs(float(slope)) < 1e-6
        # the steepest slope, at a quarter length, is pi h / L (of sin^2)
        q = AT + L / 4
        slope = (z_of(self.ev, q + 1e-6) - z_of(self.ev, q - 1e-6)) / 2e-6
        assert float(slope) == pytest.approx(math.pi * 0.1 / L, rel=1e-6)


class TestFlatTopHump:
    ev = SpeedHump(at_m=150.0, profile="flat-top", height_m=H, length_m=6.0, plateau_m=2.5)
    ramp = (6.0 - 2.5) / 2

    def test_plateau_is_exactly_the_height(self):
        x = np.linspace(150.0 + self.ramp, 150.0 + self.ramp + 2.5, 2001)
        np.testing.assert_array_equal(z_of(self.ev, x), H)
        assert self.ev.ramp_m == self.ramp

    def test_ramps_are_linear(self):
        for lo, sign in ((150.0, 1.0), (150.0 + self.ramp + 2.5, -1.0)):
            x = np.linspace(lo, lo + self.ramp, 701)
            z = z_of(self.ev, x)
            slope = np.diff(z) / np.diff(x)
            np.testing.assert_allclose(slope, sign * H / self.ramp, rtol=1e-9)
        np.testing.assert_array_equal(z_of(self.ev, [150.0, 156.0, 149.0, 157.0]), 0.0)

    def test_area_is_the_trapezoid(self):
        assert area(self.ev, 150.0, 156.0) == pytest.approx(H * (6.0 + 2.5) / 2, rel=1e-10)


# ============================================================================ pothole
class TestPothole:
    ev = Pothole(at_m=120.0, depth_m=0.05, length_m=0.6)

    def test_goes_down_by_the_depth_at_the_middle(self):
        assert z_of(self.ev, 120.3) == pytest.approx(-0.05, abs=1e-16)
        x = np.linspace(119.0, 122.0, 30001)
        z = z_of(self.ev, x)
        assert z.min() == pytest.approx(-0.05, abs=1e-8) and z.max() == 0.0
        assert abs(x[np.argmin(z)] - 120.3) < 1e-3
        np.testing.assert_array_equal(z_of(self.ev, [120.0, 120.6, 100.0, 200.0]), 0.0)

    def test_area_and_symmetry(self):
        assert area(self.ev, 120.0, 120.6) == pytest.approx(-0.05 * 0.6 / 2, rel=1e-12)
        x = np.linspace(120.0, 120.6, 601)
        np.testing.assert_allclose(z_of(self.ev, x), z_of(self.ev, x[::-1]), atol=1e-16)


# =============================================================================== step
class TestStep:
    def test_ideal_step_stays(self):
        ev = Step(at_m=300.0, height_m=0.03)
        np.testing.assert_array_equal(z_of(ev, [0.0, 299.999999, -5.0]), 0.0)
        np.testing.assert_array_equal(z_of(ev, [300.0, 300.001, 1e4, 1e7]), 0.03)

    def test_one_sample_jump_at_1_khz(self):
        ev = Step(at_m=10.0, height_m=-0.02)
        road = SyntheticRoad(RoadSpec(events=(ev,)))
        flat = SyntheticRoad(RoadSpec())
        d = (road_time_series(road, 36.0, 1e-3, 2000)
             - road_time_series(flat, 36.0, 1e-3, 2000))
        # x_k = 0.01 k m: the level is 0 up to k = 999 and -0.02 from k = 1000 on
        np.testing.assert_allclose(d[:1000], 0.0, atol=1e-17)
        np.testing.assert_allclose(d[1000:], -0.02, rtol=1e-12)

    def test_ramped_step_is_linear_then_holds(self):
        ev = Step(at_m=5.0, height_m=0.04, ramp_m=0.2)
        x = np.linspace(5.0, 5.2, 201)
        np.testing.assert_allclose(z_of(ev, x), 0.04 * (x - 5.0) / 0.2, atol=1e-16)
        assert float(z_of(ev, 5.2)) == 0.04 and float(z_of(ev, 50.0)) == 0.04
        assert float(z_of(ev, 4.99)) == 0.0
        assert ev.end_m == pytest.approx(5.2)


def test_events_sum_and_keep_the_shape():
    evs = (SpeedHump(at_m=1.0, profile="circular", height_m=0.05, length_m=2.0),
           Step(at_m=1.5, height_m=0.01))
    x = np.linspace(0.0, 4.0, 41).reshape(41, 1)
    z = event_elevation(evs, x)
    assert z.shape == (41, 1) and z.dtype == np.float64
    np.testing.assert_array_equal(z, z_of(evs[0], x) + z_of(evs[1], x))
    assert event_elevation((), [1.0, 2.0]).tolist() == [0.0, 0.0]
    with pytest.raises(RoadError, match="x_m must be finite"):
        event_elevation(evs, [0.0, math.nan])
    with pytest.raises(RoadError, match="road events must be SpeedHump, Pothole, Step, Grade "
                                        "or Hill, got str"):
        event_elevation(("hump",), [0.0])


# ========================================================================= text specs
SPECS = [
    ("hump:circular:h=0.075,l=3.7@100",
     SpeedHump(at_m=100.0, profile="circular", height_m=0.075, length_m=3.7)),
    ("hump:flat-top:h=0.075,l=6,p=2.5@150",
     SpeedHump(at_m=150.0, profile="flat-top", height_m=0.075, length_m=6.0, plateau_m=2.5)),
    ("hump:sinusoidal:h=0.1,l=3.7@200",
     SpeedHump(at_m=200.0, profile="sinusoidal", height_m=0.1, length_m=3.7)),
    ("pothole:d=0.05,l=0.6@120", Pothole(at_m=120.0, depth_m=0.05, length_m=0.6)),
    ("step:h=0.03@300", Step(at_m=300.0, height_m=0.03)),
    ("step:h=-0.02,r=0.1@400", Step(at_m=400.0, height_m=-0.02, ramp_m=0.1)),
]


@pytest.mark.parametrize("spec,ev", SPECS, ids=[s for s, _ in SPECS])
def test_spec_parses_and_formats_back(spec, ev):
    assert parse_event(spec) == ev
    assert format_event(ev) == spec
    assert parse_event(format_event(ev)) == ev


def test_spec_syntax_is_lenient_about_blanks_case_and_key_order():
    assert parse_event("  HUMP : Flat-Top : p=2.5 , L=6 , h=0.075 @ 150 ") == SPECS[1][1]
    assert parse_events("hump:circular:h=0.075,l=3.7@100; ;step:h=0.03@300;") == (
        SPECS[0][1], SPECS[4][1])
    assert parse_events(["pothole:d=0.05,l=0.6@120", SPECS[4][1]]) == (SPECS[3][1],
                                                                         SPECS[4][1])
    assert parse_events("") == () and parse_events(None) == () and parse_events(()) == ()
    assert rp.format_events([e for _, e in SPECS[:2]]) == "; ".join(s for s, _ in SPECS[:2])


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
pos = st.floats(min_value=1e-6, max_value=1e3, allow_nan=False)
height = st.floats(min_value=1e-6, max_value=1.0, allow_nan=False)


@st.composite
def events(draw):
    kind = draw(st.sampled_from(["circular", "flat-top", "sinusoidal", "pothole", "step"]))
    at = draw(finite)
    if kind == "pothole":
        return Pothole(at_m=at, depth_m=draw(height), length_m=draw(pos))
    if kind == "step":
        return Step(at_m=at, height_m=draw(height) * draw(st.sampled_from([1, -1])),
                    ramp_m=draw(st.one_of(st.just(0.0), pos)))
    length = draw(pos)
    if kind == "flat-top":
        return SpeedHump(at_m=at, profile=kind, height_m=draw(height), length_m=length,
                         plateau_m=length * draw(st.floats(0.01, 0.99)))
    h = min(draw(height), length / 2)
    return SpeedHump(at_m=at, profile=kind, height_m=h, length_m=length)


@given(events())
@settings(max_examples=300, deadline=None)
def test_any_event_round_trips_exactly(ev):
    assert parse_event(format_event(ev)) == ev


BAD_SPECS = [
    ("bump:h=1@2", r"^road event 'bump:h=1@2': unknown kind 'bump' \(kinds: hump, pothole, "
                   r"step, grade, hill\)$"),
    ("hump:h=0.1,l=3@5", r"a hump is hump:PROFILE:KEY=VALUE,...@AT with PROFILE one of "
                         r"circular, flat-top, sinusoidal"),
    ("hump:round:h=0.1,l=3@5", r"unknown hump profile 'round' \(profiles: circular, "
                               r"flat-top, sinusoidal\)"),
    ("pothole:d=0.05,l=0.6", r"missing '@AT' \(the start distance in m\), e\.g\. "
                             r"pothole:d=0\.05,l=0\.6@120$"),
    ("pothole:d=0.05,l=0.6@x", r"start distance 'x' after '@' is not a number"),
    ("pothole:d=0.05@1", r"missing l= \(length_m\)"),
    ("pothole:d=0.05,l=abc@1", r"l='abc' is not a number \(length_m\)"),
    ("step:h0.03@3", r"bad token 'h0.03' \(expected KEY=VALUE with KEY one of h \(height_m\), "
                     r"r \(ramp_m\)\)"),
    ("step:h=0.03,q=1@3", r"unknown key 'q' for a step \(keys: h \(height_m\), r \(ramp_m\)\)"),
    ("step:h=0.1,h=0.2@3", r"key 'h' given twice"),
    ("step:h=0.1:x@3", r"a step is step:KEY=VALUE,...@AT"),
    ("hump:flat-top:h=0.1,l=3@0", r"missing p= \(plateau_m\) of a flat-top hump"),
    # the dataclasses' checks, named by field, behind the spec
    ("pothole:d=-0.05,l=0.6@120", r"^road event 'pothole:d=-0.05,l=0.6@120': Pothole\.depth_m "
                                  r"must be a finite number > 0 m, got -0\.05$"),
    ("pothole:d=50,l=0.6@1", r"Pothole\.depth_m 50\.0 m exceeds the plausibility limit 1 m "
                             r"\(is it in mm\?\)"),
    ("pothole:d=0.05,l=0@1", r"Pothole\.length_m must be a finite number > 0 m, got 0\.0"),
    ("hump:circular:h=0.1,l=-3@0", r"SpeedHump\.length_m must be a finite number > 0 m, got "
                                   r"-3\.0"),
    ("hump:circular:h=0.1,l=3,p=1@0", r"SpeedHump\.plateau_m applies only to profile "
                                      r"'flat-top', got 1\.0 for profile 'circular'"),
    ("hump:flat-top:h=0.1,l=3,p=3@0", r"SpeedHump\.plateau_m must be > 0 m and < length_m = "
                                      r"3\.0 m for profile 'flat-top', got 3\.0"),
    ("hump:flat-top:h=0.1,l=3,p=4@0", r"SpeedHump\.plateau_m must be > 0 m and < length_m"),
    ("hump:circular:h=0.8,l=1@0", r"SpeedHump\.height_m must be <= length_m / 2 = 0\.5 m for "
                                  r"profile 'circular'"),
    ("hump:sinusoidal:h=0,l=1@0", r"SpeedHump\.height_m must be a finite number > 0 m, got "
                                  r"0\.0"),
    ("step:h=0@3", r"Step\.height_m must be a finite nonzero number in m, got 0\.0"),
    ("step:h=nan@3", r"Step\.height_m must be a finite number in m, got nan"),
    ("step:h=0.1,r=-1@3", r"Step\.ramp_m must be a finite number >= 0 m, got -1\.0"),
    ("step:h=0.1@inf", r"Step\.at_m must be a finite number in m, got inf"),
]


@pytest.mark.parametrize("spec,match", BAD_SPECS, ids=[s for s, _ in BAD_SPECS])
def test_bad_spec_is_one_line_naming_the_token_or_field(spec, match):
    with pytest.raises(RoadError, match=match) as info:
        parse_event(spec)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"road event {spec.strip()!r}: ")


@pytest.mark.parametrize("make,match", [
    (lambda: SpeedHump(at_m=0, profile="bumpy", height_m=0.1, length_m=3),
     r"SpeedHump\.profile must be one of circular, flat-top, sinusoidal, got 'bumpy'"),
    (lambda: SpeedHump(at_m=math.nan, profile="circular", height_m=0.1, length_m=3),
     r"SpeedHump\.at_m must be a finite number in m, got nan"),
    (lambda: SpeedHump(at_m=0, profile="circular", height_m="tall", length_m=3),
     r"SpeedHump\.height_m must be a finite number in m, got 'tall'"),
    (lambda: SpeedHump(at_m=0, profile="circular", height_m=True, length_m=3),
     r"SpeedHump\.height_m must be a finite number in m, got True"),
    (lambda: Pothole(at_m=0, depth_m=0.05, length_m=math.inf),
     r"Pothole\.length_m must be a finite number in m, got inf"),
    (lambda: Step(at_m=0, height_m=-2.0), r"Step\.height_m -2\.0 m exceeds the plausibility"),
    (lambda: parse_events([3]), r"road events must be specs or SpeedHump, Pothole, Step, "
                                r"Grade or Hill "
                                r"objects, got int"),
    (lambda: parse_event(3), r"a road event spec must be a string, got int"),
    (lambda: format_event("hump"), r"not a road event: str"),
    (lambda: RoadSpec(events="step:h=1e3@0"), r"Step\.height_m 1000\.0 m exceeds"),
])
def test_bad_event_objects_name_the_field(make, match):
    with pytest.raises(RoadError, match=match):
        make()


def test_events_are_frozen_values():
    ev = parse_event("hump:Circular:h=0.075,l=3.7@100")
    assert ev.profile == "circular" and ev.end_m == pytest.approx(103.7)
    with pytest.raises(AttributeError):
        ev.height_m = 0.1  # type: ignore[misc]
    assert hash(ev) == hash(SPECS[0][1])
    assert math.isnan(ev.ramp_m) and math.isnan(SPECS[1][1].radius_m)


# ============================================================ on an ISO 8608 road
ALL = tuple(e for _, e in SPECS)


def test_events_on_an_iso_road_superpose():
    x = np.linspace(90.0, 410.0, 64001)
    base = SyntheticRoad(RoadSpec("C", seed=4)).elevation_m(x)
    road = SyntheticRoad(RoadSpec("C", seed=4, events=ALL))
    np.testing.assert_array_equal(road.elevation_m(x), base + event_elevation(ALL, x))
    # and each event alone, independently of event_elevation
    alone = sum(z_of(e, x) for e in ALL)
    np.testing.assert_allclose(road.elevation_m(x) - base, alone, rtol=0, atol=1e-15)
    # far from the events (before the first, between them) the road is the ISO road
    far = (x < 100.0) | ((x > 103.7) & (x < 120.0))
    np.testing.assert_array_equal(road.elevation_m(x)[far], base[far])


def test_a_spec_without_events_is_the_iso_road_bit_for_bit():
    x = np.linspace(-50.0, 500.0, 5001)
    a = SyntheticRoad(RoadSpec("B", seed=2)).elevation_m(x)
    b = SyntheticRoad(RoadSpec("B", seed=2, events=())).elevation_m(x)
    np.testing.assert_array_equal(a, b)
    assert RoadSpec(events=["step:h=0.03@300"]) == RoadSpec(events=(Step(at_m=300, height_m=0.03),))
    assert RoadSpec(events="hump:circular:h=0.075,l=3.7@100;step:h=0.03@300").events == (
        ALL[0], ALL[4])


@pytest.mark.parametrize("chunk", [1, 7, 100, 999])
def test_chunks_equal_the_whole_with_events(chunk):
    road = SyntheticRoad(RoadSpec("B", seed=1, events=ALL))
    n = 40_000                                        # 400 m at 36 km/h: every event
    whole = road_time_series(road, 36.0, 1e-3, n)
    parts = np.concatenate([road_time_series(road, 36.0, 1e-3, min(chunk, n - k), start_index=k)
                            for k in range(0, n, chunk)])
    np.testing.assert_array_equal(parts, whole)


@given(st.lists(st.integers(1, 5000), min_size=1, max_size=30))
@settings(max_examples=30, deadline=None)
def test_random_chunkings_equal_the_whole(sizes):
    road = _ROAD_WITH_EVENTS
    n = sum(sizes)
    whole = road_time_series(road, 80.0, 1e-3, n, start_index=4400)
    k, parts = 4400, []
    for m in sizes:
        parts.append(road_time_series(road, 80.0, 1e-3, m, start_index=k))
        k += m
    np.testing.assert_array_equal(np.concatenate(parts), whole)


_ROAD_WITH_EVENTS = SyntheticRoad(RoadSpec("D", seed=9, events=ALL))


def test_describe_names_the_events():
    d = SyntheticRoad(RoadSpec(events=ALL[:2])).describe()
    assert d.endswith("events: hump:circular:h=0.075,l=3.7@100; "
                      "hump:flat-top:h=0.075,l=6,p=2.5@150")
    assert "events" not in SyntheticRoad(RoadSpec()).describe()


# ==================================================================== on a CSV road
def _csv(tmp_path, head="", rows=None, name="road.csv"):
    rows = rows if rows is not None else [(0.0, 0.0), (100.0, 0.01), (200.0, -0.01),
                                          (400.0, 0.0)]
    p = tmp_path / name
    p.write_text("distance_m,elevation_m\n" + head + "".join(f"{a},{b}\n" for a, b in rows))
    return p


def test_measured_road_with_events_superposes(tmp_path):
    plain = MeasuredRoad.from_csv(_csv(tmp_path))
    road = MeasuredRoad.from_csv(_csv(tmp_path), events=ALL)
    x = np.linspace(0.0, 400.0, 40001)
    np.testing.assert_array_equal(road.elevation_m(x),
                                  plain.elevation_m(x) + event_elevation(ALL, x))
    assert road.events == ALL
    assert road.describe().endswith("events: " + rp.format_events(ALL))
    arr = MeasuredRoad([0.0, 400.0], [0.0, 0.0], events="step:h=0.03@300")
    assert float(arr.elevation_m(350.0)) == pytest.approx(0.03)


def test_csv_event_lines(tmp_path):
    head = ("# a measured road with a hump and, further on, a pothole\n"
            "#event: hump:circular:h=0.075,l=3.7@100\n"
            "  # Event :  pothole:d=0.05,l=0.6@120 ; step:h=0.03@300\n")
    p = _csv(tmp_path, head)
    road = MeasuredRoad.from_csv(p, events=["step:h=-0.01,r=0.1@350"])
    assert road.events == (ALL[0], ALL[3], ALL[4], Step(at_m=350.0, height_m=-0.01, ramp_m=0.1))
    assert road.distances_m.tolist() == [0.0, 100.0, 200.0, 400.0]   # the rows are unchanged
    x = np.linspace(0.0, 400.0, 4001)
    np.testing.assert_array_equal(
        road.elevation_m(x),
        MeasuredRoad.from_csv(_csv(tmp_path, "", name="plain.csv")).elevation_m(x)
        + event_elevation(road.events, x))


@pytest.mark.parametrize("head,match", [
    ("# event: hump:circular:h=0.075,l3.7@100\n",
     r"road\.csv line 2: road event 'hump:circular:h=0.075,l3.7@100': bad token 'l3.7'"),
    ("\n# event:\n", r"road\.csv line 3: '# event:' holds no road event spec"),
    ("# event: pothole:d=0.05,l=0.6@500\n",
     r"road\.csv line 2: road event 'pothole:d=0.05,l=0.6@500' starts at 500\.0 m, outside "
     r"the measured road \[0, 400\] m"),
])
def test_csv_event_errors_name_the_line(tmp_path, head, match):
    with pytest.raises(RoadError, match=match):
        MeasuredRoad.from_csv(_csv(tmp_path, head))


def test_an_event_outside_a_measured_road_is_refused(tmp_path):
    with pytest.raises(RoadError, match=r"<arrays>: road event 'step:h=0.03@-1' starts at "
                                        r"-1\.0 m, outside the measured road \[0, 10\] m"):
        MeasuredRoad([0.0, 10.0], [0.0, 0.0], events="step:h=0.03@-1")
    # at the ends (to 1e-9 m) is inside
    MeasuredRoad([0.0, 10.0], [0.0, 0.0], events="step:h=0.03@10.0000000005")


def test_hold_past_the_end_keeps_the_events(tmp_path):
    road = MeasuredRoad.from_csv(_csv(tmp_path, "# event: step:h=0.03@300\n"), past_end="hold")
    assert float(road.elevation_m(1000.0)) == pytest.approx(0.03)


# ====================================================== the node, launcher, emulator, engine
def test_road_node_parameter_builds_the_same_road(tmp_path):
    pytest.importorskip("rclpy")
    from road_profile.nodes.road_node import ROAD_PARAMS, road_from_params
    from seat_common.paramspec import validate_value

    spec = {s.name: s for s in ROAD_PARAMS}["road_events"]
    assert spec.default == "" and validate_value(spec, "step:h=0.03@300") == "step:h=0.03@300"
    cfg = {s.name: s.default for s in ROAD_PARAMS}
    assert road_from_params(cfg).spec == RoadSpec()                       # empty = none
    cfg.update(road_class="C", seed=5, road_events="hump:circular:h=0.075,l=3.7@100; "
                                                   "step:h=0.03@300")
    road = road_from_params(cfg)
    assert road.spec == RoadSpec("C", seed=5, events=(ALL[0], ALL[4]))
    np.testing.assert_array_equal(
        road_time_series(road, 100.0, 1e-3, 12_000),
        road_time_series(SyntheticRoad(RoadSpec("C", seed=5, events=(ALL[0], ALL[4]))),
                         100.0, 1e-3, 12_000))
    cfg.update(road_csv=str(_csv(tmp_path, "# event: pothole:d=0.05,l=0.6@120\n")))
    csv_road = road_from_params(cfg)
    assert csv_road.events == (ALL[3], ALL[0], ALL[4])
    cfg.update(road_events="step:h=0.03")
    with pytest.raises(RoadError, match=r"road event 'step:h=0.03': missing '@AT'"):
        road_from_params(cfg)


def test_launcher_passes_the_events_to_the_road_node_and_the_emulator(tmp_path):
    pytest.importorskip("rclpy")
    from seatstack.launch.graph import RunOptions, build_params, emulator_args

    specs = ("hump:circular:h=0.075,l=3.7@100", "step:h=0.03@300")
    opt = RunOptions(road_events=specs, duration_s=5.0)
    params = build_params(opt)
    assert params["road_profile"]["ros__parameters"]["road_events"] == "; ".join(specs)
    args = emulator_args(opt, params)
    got = [args[i + 1] for i, a in enumerate(args) if a == "--road-event"]
    assert got == list(specs)
    assert build_params(RunOptions())["road_profile"]["ros__parameters"]["road_events"] == ""
    assert "--road-event" not in emulator_args(RunOptions(), build_params(RunOptions()))
    with pytest.raises(RoadError, match=r"^road event 'pothole:d=-0.05,l=0.6@120': "
                                        r"Pothole\.depth_m must be"):
        build_params(RunOptions(road_events=("pothole:d=-0.05,l=0.6@120",)))
    # a CSV road is read with the events: one outside it stops the run before it starts
    p = _csv(tmp_path)
    with pytest.raises(RoadError, match=r"starts at 900\.0 m, outside the measured road"):
        build_params(RunOptions(road_csv=str(p), road_events=("step:h=0.03@900",)))


def test_emulator_option_and_road(capsys):
    from seat_hardware.emulator import parse_args
    cfg = parse_args(["--road-event", "hump:circular:h=0.075,l=3.7@100",
                      "--road-event", "step:h=0.03@300"])
    assert cfg.road_events == (ALL[0], ALL[4])
    assert parse_args([]).road_events == ()
    with pytest.raises(SystemExit) as info:
        parse_args(["--road-event", "step:h=0.03"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["ERROR: emulator: argument --road-event: road event 'step:h=0.03': missing "
                   "'@AT' (the start distance in m), e.g. step:h=0.03@300"]


def test_emulator_builds_the_node_road(monkeypatch):
    """The emulator's road (its RoadSpec call) equals the road node's for the same options."""
    pytest.importorskip("rclpy")
    from road_profile.nodes.road_node import ROAD_PARAMS, road_from_params
    from seat_hardware import emulator as em
    cfg = em.parse_args(["--road-class", "D", "--seed", "3", "--road-event",
                         "pothole:d=0.05,l=0.6@120", "--transport", "udp", "--port", "0",
                         "--insecure-link"])   # (no link is opened here)
    monkeypatch.setattr(em.Emulator, "_open_link", lambda self: None)
    emu = em.Emulator(cfg)
    node_cfg = {s.name: s.default for s in ROAD_PARAMS}
    node_cfg.update(road_class="D", seed=3, road_events="pothole:d=0.05,l=0.6@120")
    assert emu.road.spec == road_from_params(node_cfg).spec


def test_offline_engine_scenario_includes_the_events():
    from seat_study.engine import Scenario, road_samples
    sc = Scenario(road_class="C", seed=2, speed_kmh=36.0, distance_m=150.0,
                  road_events=("hump:circular:h=0.075,l=3.7@100",))
    assert sc.road_spec() == RoadSpec("C", seed=2, events=(ALL[0],))
    ref = road_time_series(SyntheticRoad(RoadSpec("C", seed=2, events=(ALL[0],))), 36.0, 1e-3,
                           15_000)
    np.testing.assert_array_equal(road_samples(sc), ref)
    # on top of a full spec override, after its own events
    sc2 = Scenario(road=RoadSpec("A", seed=1, events=(ALL[4],)), road_events=(ALL[3],))
    assert sc2.road_spec().events == (ALL[4], ALL[3])
    assert Scenario().road_spec() == RoadSpec()


def test_run_command_option_is_repeatable():
    from seatstack.commands.run import add_parser
    p = argparse.ArgumentParser()
    add_parser(p)
    args = p.parse_args(["--road-event", "hump:circular:h=0.075,l=3.7@100",
                         "--road-event", "step:h=0.03@300"])
    assert args.road_events == ["hump:circular:h=0.075,l=3.7@100", "step:h=0.03@300"]
    assert p.parse_args([]).road_events == []


def test_events_module_imports_no_ros():
    src = (pathlib.Path(rp.__file__).parent / "events.py").read_text()
    assert "rclpy" not in src

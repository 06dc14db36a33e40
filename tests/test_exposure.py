"""Daily exposure of a day of several drives: A(8), daily VDV, Directive 2002/44/EC values.

References, independent of the module's own formulas where possible:

* hand arithmetic (written out in each test);
* a real Wk-weighted seat acceleration from the offline engine, split into pieces whose a_w
  and VDV are computed here directly with numpy: the daily figures of the pieces must equal
  those of the whole drive;
* published numbers that could be read here (searched: HSE L141, the EU non-binding guide to
  good practice for Directive 2002/44/EC, the HSE calculators, Safe Work Australia's guide,
  ISO 2631-1 Annex). No published *whole-body* worked example giving a magnitude, a time and the
  resulting A(8), and no worked example of a daily VDV, could be read: the search returned
  only the guides' front matter. What could be read, and is tested below, is
  (1) the HSE hand-arm vibration "ready reckoner" (http://www.hse.gov.uk/VIBRATION/hav/
  readyreckoner.htm, the stored copy dated 2009-07-31): 5 m/s^2 for 3 hours is 150 exposure
  points, the exposure action value 2.5 m/s^2 A(8) is 100 points, the limit 5 m/s^2 A(8) is
  400 points, and points double with time and add up over tools. That is hand-arm vibration
  (Directive Annex A), whose A(8) has the same time normalisation a sqrt(T / 8 h) as the
  whole-body one; only that normalisation is tested with it, not the whole-body action and
  limit values. (2) the colour key of the HSE
  Whole-Body Vibration Calculator, version 1.06, March 2006 (read in a transcription at
  https://www.scribd.com/document/718383970/HSE-Vibration-Calculator): "EAV (0.5 m/s² A(8))"
  is 100 points and "ELV (1.15 m/s² A(8))" is 529 points.

A second search (2026-12-24, for the fleet analysis of issue 14) looked again, harder: HSE
L141 (a 56-page web copy of its first edition), the HSE whole-body and hand-arm ready
reckoners, Safe Work Australia's "Guide to measuring and assessing workplace exposure to
whole-body vibration" (two copies), the EU "Guide to good practice on Whole-Body Vibration"
(v6.7g, 2006) and the 2008 non-binding guide, a German edition of that guide whose Annex E
announces worked examples, the Italian physical-agents portal's WBV calculator, ISO 2631-1
and UK SI 2005/1093 Schedule 2. What could be read gives the formulas, the action and
limit values and the guides' tables of contents; the pages holding the worked examples were
never among what could be read, so there is still no published whole-body example with
numbers to reproduce here, and none is made up. (A journal table of haul-truck drivers'
A(8) values, PMC5928797 Table 2, gives results normalised to 8 h, not the magnitudes and
times a calculation would start from.)

Plain unit tests: no ROS, no child process.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from seat_control.comfort.exposure import (ACTION_A8_M_S2, ACTION_VDV_M_S175, LIMIT_A8_M_S2,
                                           LIMIT_VDV_M_S175, REFERENCE_DURATION_S,
                                           DailyExposure, PartialExposure, daily_exposure)
from seat_control.comfort.metrics import evaluate, weighted_acceleration
from seat_control.errors import ComfortInputError

H = 3600.0


# --- single exposures, by hand --------------------------------------------------------------

def test_eight_hours_at_one_m_s2_is_a8_one():
    d = daily_exposure([PartialExposure(1.0, 8 * H)])
    assert d.a8_m_s2 == 1.0                  # 1.0 * sqrt(8/8)
    assert d.partial_a8_m_s2 == (1.0,)
    assert d.exposure_s == 28_800.0
    assert d.aw_eq_m_s2 == 1.0
    assert d.a8_action_reached and not d.a8_limit_reached    # 0.5 <= 1.0 < 1.15


def test_two_hours_at_one_m_s2_is_a8_half():
    d = daily_exposure([PartialExposure(1.0, 2 * H)])
    assert d.a8_m_s2 == 0.5                  # 1.0 * sqrt(2/8) = sqrt(0.25), exact in binary
    assert d.a8_action_reached               # exactly at the action value counts as reached


def test_time_to_action_value_at_one_m_s2_is_two_hours():
    # 8 h * (0.5 / 1.0)^2 = 8 h * 0.25 = 2 h = 7200 s; limit: 8 h * 1.15^2 = 10.58 h
    d = daily_exposure([PartialExposure(1.0, 5 * H)])
    assert d.time_to_a8_action_s == 7200.0
    assert d.time_to_a8_limit_s == pytest.approx(10.58 * H, rel=1e-14)


def test_constants_are_the_directives():
    # Directive 2002/44/EC Article 3(2)(a) limit and (b) action values, whole-body vibration
    assert (ACTION_A8_M_S2, LIMIT_A8_M_S2) == (0.5, 1.15)
    assert (ACTION_VDV_M_S175, LIMIT_VDV_M_S175) == (9.1, 21.0)
    assert REFERENCE_DURATION_S == 28_800.0
    d = daily_exposure([PartialExposure(0.1, 60.0, 0.2)])
    assert (d.a8_action_m_s2, d.a8_limit_m_s2) == (0.5, 1.15)
    assert (d.vdv_action_m_s175, d.vdv_limit_m_s175) == (9.1, 21.0)


# --- a two-operation day, by hand -----------------------------------------------------------

def test_two_operation_day_by_hand():
    # 0.6 m/s^2 for 3 h, then 0.3 m/s^2 for 4 h:
    #   sum aw_i^2 T_i = 0.36 * 3 h + 0.09 * 4 h = 1.08 h + 0.36 h = 1.44 m^2/s^4 h
    #   A(8) = sqrt(1.44 / 8) = sqrt(0.18) = 0.424264068711928...
    #   A_1(8) = 0.6 sqrt(3/8) = sqrt(0.135) = 0.367423461417476...
    #   A_2(8) = 0.3 sqrt(4/8) = sqrt(0.045) = 0.212132034355964...
    #   A_1^2 + A_2^2 = 0.135 + 0.045 = 0.18 = A(8)^2
    #   a_eq over the 7 h = sqrt(1.44 / 7) = 0.453557367611073...
    #   time to 0.5: A(8)^2 grows as 0.18 * t / 7 h, reaches 0.25 at t = 7 h * 0.25 / 0.18
    #   = 9.7222 h = 35 000 s
    d = daily_exposure([PartialExposure(0.6, 3 * H, label="morning"),
                        PartialExposure(0.3, 4 * H, label="afternoon")])
    assert d.a8_m_s2 == pytest.approx(0.424264068711928, rel=1e-14)
    assert d.a8_m_s2 == pytest.approx(math.sqrt(0.18), rel=1e-15)
    assert d.partial_a8_m_s2 == pytest.approx((0.367423461417476, 0.212132034355964), rel=1e-14)
    assert sum(a * a for a in d.partial_a8_m_s2) == pytest.approx(d.a8_m_s2 ** 2, rel=1e-15)
    assert d.aw_eq_m_s2 == pytest.approx(0.453557367611073, rel=1e-14)
    assert d.exposure_s == 7 * H
    assert d.time_to_a8_action_s == pytest.approx(35_000.0, rel=1e-14)
    assert not d.a8_action_reached and not d.a8_limit_reached
    assert d.labels == ("morning", "afternoon")
    assert d.vdv_m_s175 is None and d.partial_vdv_m_s175 == (None, None)
    assert d.vdv_action_reached is None and d.time_to_vdv_action_s is None


def test_daily_vdv_by_hand():
    # VDV_1 = 4, VDV_2 = 6: (4^4 + 6^4)^(1/4) = (256 + 1296)^(1/4) = 1552^(1/4)
    #   = sqrt(39.3954) = 6.27658
    # over 1 h + 2 h = 3 h; time to 9.1 at the same dose rate: 3 h * (9.1 / 1552^(1/4))^4
    #   = 3 h * 9.1^4 / 1552 = 3 h * 6857.4961 / 1552 = 13.2555 h
    d = daily_exposure([PartialExposure(0.3, 1 * H, 4.0), PartialExposure(0.4, 2 * H, 6.0)])
    assert d.vdv_m_s175 == pytest.approx(1552 ** 0.25, rel=1e-15)
    assert d.vdv_m_s175 == pytest.approx(6.27658, rel=1e-6)
    assert d.partial_vdv_m_s175 == (4.0, 6.0)
    assert d.time_to_vdv_action_s == pytest.approx(3 * H * 6857.4961 / 1552, rel=1e-12)
    assert d.time_to_vdv_limit_s == pytest.approx(3 * H * 194_481 / 1552, rel=1e-12)  # 21^4
    assert d.vdv_action_reached is False and d.vdv_limit_reached is False


def test_vdv_is_none_if_any_part_lacks_it():
    d = daily_exposure([PartialExposure(0.3, H, 4.0), PartialExposure(0.3, H)])
    assert d.vdv_m_s175 is None and d.partial_vdv_m_s175 == (4.0, None)
    assert d.vdv_limit_reached is None and d.time_to_vdv_limit_s is None


def test_k_multiplies_a8_and_vdv():
    # k = 1.4 (the Directive's horizontal-axis factor): A(8) = 1.4 * 0.5 * sqrt(8/8) = 0.7,
    # VDV = 1.4 * 5 = 7; the time to 0.5 m/s^2 is 8 h * (0.5 / 0.7)^2
    d = daily_exposure([PartialExposure(0.5, 8 * H, 5.0)], k=1.4)
    assert d.a8_m_s2 == pytest.approx(0.7, rel=1e-15)
    assert d.vdv_m_s175 == pytest.approx(7.0, rel=1e-15)
    assert d.aw_eq_m_s2 == 0.5               # without k
    assert d.time_to_a8_action_s == pytest.approx(8 * H * (0.5 / 0.7) ** 2, rel=1e-14)
    assert d.k == 1.4


# --- splitting one long drive gives the same daily figures ------------------------------------

@pytest.fixture(scope="module")
def weighted_drive():
    """Wk-weighted seat acceleration of a real drive (offline engine, passive seat, 1 kHz)."""
    from seat_study.engine import Scenario, run_scenario
    r = run_scenario(Scenario(road_class="C", speed_kmh=60, distance_m=300,
                              controller="passive"))
    fs = 1.0 / r.trajectory.dt_s
    assert fs == 1000.0
    accel = np.asarray(r.trajectory.accel, dtype=float)
    aw = weighted_acceleration(accel, fs)    # the package's Wk, as evaluate() weights
    return accel, aw, fs


def _piece(aw: np.ndarray, fs: float, label: str) -> PartialExposure:
    """a_w (r.m.s.), duration and VDV (fourth root of the integral of aw^4 dt) of a piece."""
    return PartialExposure(aw_m_s2=float(np.sqrt(np.mean(aw ** 2))),
                           duration_s=aw.size / fs,
                           vdv_m_s175=float((np.sum(aw ** 4) / fs) ** 0.25), label=label)


def test_weighted_signal_is_evaluates(weighted_drive):
    accel, aw, fs = weighted_drive
    m = evaluate(accel, fs)
    assert m.aw_rms == pytest.approx(float(np.sqrt(np.mean(aw ** 2))), rel=1e-12)
    assert m.vdv == pytest.approx(float((np.sum(aw ** 4) / fs) ** 0.25), rel=1e-12)


def test_splitting_one_drive_gives_the_same_daily_figures(weighted_drive):
    accel, aw, fs = weighted_drive
    cuts = (4_321, 11_000)                   # unequal pieces of the 18 000 samples
    pieces = np.split(aw, cuts)
    assert [p.size for p in pieces] == [4_321, 6_679, 7_000]
    split = daily_exposure([_piece(p, fs, f"piece {i}") for i, p in enumerate(pieces)])
    whole = daily_exposure([_piece(aw, fs, "whole")])

    for field in ("exposure_s", "aw_eq_m_s2", "a8_m_s2", "vdv_m_s175", "time_to_a8_action_s",
                  "time_to_a8_limit_s", "time_to_vdv_action_s", "time_to_vdv_limit_s"):
        assert getattr(split, field) == pytest.approx(getattr(whole, field), rel=1e-12), field
    for field in ("a8_action_reached", "a8_limit_reached", "vdv_action_reached",
                  "vdv_limit_reached"):
        assert getattr(split, field) == getattr(whole, field), field
    assert sum(a * a for a in split.partial_a8_m_s2) == pytest.approx(split.a8_m_s2 ** 2,
                                                                      rel=1e-12)
    assert whole.exposure_s == pytest.approx(18.0, rel=1e-15)

    # and the whole drive's figures are evaluate()'s, for an exposure of the drive's length
    m = evaluate(accel, fs, exposure_h=whole.exposure_s / H)
    assert whole.a8_m_s2 == pytest.approx(m.a8, rel=1e-12)
    assert whole.vdv_m_s175 == pytest.approx(m.vdv, rel=1e-12)
    assert m.vdv_exposure == pytest.approx(m.vdv, rel=1e-12)


def test_a_day_of_repeated_drives_scales_as_sqrt_and_fourth_root(weighted_drive):
    # n identical drives: A(8) grows as sqrt(n), the daily VDV as n^(1/4)
    _, aw, fs = weighted_drive
    one = _piece(aw, fs, "drive")
    d1 = daily_exposure([one])
    d16 = daily_exposure([one] * 16)
    assert d16.a8_m_s2 == pytest.approx(4.0 * d1.a8_m_s2, rel=1e-12)
    assert d16.vdv_m_s175 == pytest.approx(2.0 * d1.vdv_m_s175, rel=1e-12)
    assert d16.time_to_a8_action_s == pytest.approx(d1.time_to_a8_action_s, rel=1e-12)
    assert d16.time_to_vdv_action_s == pytest.approx(d1.time_to_vdv_action_s, rel=1e-12)


# --- thresholds -----------------------------------------------------------------------------

def test_exactly_at_the_values_counts_as_reached():
    # 0.5 m/s^2 for 8 h: A(8) = 0.5; VDV 9.1 and 21 given directly
    at_action = daily_exposure([PartialExposure(0.5, 8 * H, 9.1)])
    assert at_action.a8_m_s2 == 0.5 and at_action.vdv_m_s175 == 9.1
    assert at_action.a8_action_reached and at_action.vdv_action_reached is True
    assert not at_action.a8_limit_reached and at_action.vdv_limit_reached is False
    at_limit = daily_exposure([PartialExposure(1.15, 8 * H, 21.0)])
    assert at_limit.a8_m_s2 == 1.15 and at_limit.vdv_m_s175 == 21.0
    assert at_limit.a8_limit_reached and at_limit.vdv_limit_reached is True


def test_just_below_the_values_is_not_reached():
    below = daily_exposure([PartialExposure(math.nextafter(0.5, 0.0), 8 * H,
                                            math.nextafter(9.1, 0.0))])
    assert not below.a8_action_reached and below.vdv_action_reached is False
    below_limit = daily_exposure([PartialExposure(1.149, 8 * H, 20.99)])
    assert below_limit.a8_action_reached and not below_limit.a8_limit_reached
    assert below_limit.vdv_action_reached is True and below_limit.vdv_limit_reached is False


# --- time to reach: the round trip ----------------------------------------------------------

@pytest.mark.parametrize("value", [ACTION_A8_M_S2, LIMIT_A8_M_S2])
def test_time_to_a8_value_round_trip(value):
    day = [PartialExposure(0.6, 3 * H), PartialExposure(0.3, 4 * H)]
    d = daily_exposure(day)
    t = d.time_to_a8_action_s if value == ACTION_A8_M_S2 else d.time_to_a8_limit_s
    # the same vibration continued: every part stretched by t / T
    s = t / d.exposure_s
    longer = daily_exposure([PartialExposure(p.aw_m_s2, p.duration_s * s) for p in day])
    assert longer.exposure_s == pytest.approx(t, rel=1e-14)
    assert longer.a8_m_s2 == pytest.approx(value, rel=1e-12)
    # and one part at the equivalent magnitude for t
    single = daily_exposure([PartialExposure(d.aw_eq_m_s2, t)])
    assert single.a8_m_s2 == pytest.approx(value, rel=1e-12)


@pytest.mark.parametrize("value", [ACTION_VDV_M_S175, LIMIT_VDV_M_S175])
def test_time_to_vdv_value_round_trip(value):
    d = daily_exposure([PartialExposure(0.3, 1 * H, 4.0), PartialExposure(0.4, 2 * H, 6.0)])
    t = d.time_to_vdv_action_s if value == ACTION_VDV_M_S175 else d.time_to_vdv_limit_s
    # the same dose rate continued: VDV^4 grows in proportion to time
    s = t / d.exposure_s
    longer = daily_exposure([PartialExposure(0.3, 1 * H * s, 4.0 * s ** 0.25),
                             PartialExposure(0.4, 2 * H * s, 6.0 * s ** 0.25)])
    assert longer.vdv_m_s175 == pytest.approx(value, rel=1e-12)


def test_time_to_reach_is_total_time_and_may_be_already_past():
    # 1.0 m/s^2 for 5 h: the action value was reached after 2 h, before the 5 h
    d = daily_exposure([PartialExposure(1.0, 5 * H)])
    assert d.a8_action_reached and d.time_to_a8_action_s < d.exposure_s


def test_zero_vibration_never_reaches():
    d = daily_exposure([PartialExposure(0.0, 8 * H, 0.0)])
    assert d.a8_m_s2 == 0.0 and d.vdv_m_s175 == 0.0
    assert d.time_to_a8_action_s == math.inf and d.time_to_a8_limit_s == math.inf
    assert d.time_to_vdv_action_s == math.inf and d.time_to_vdv_limit_s == math.inf
    out = d.as_dict()
    assert out["time_to_a8_action_s"] is None and out["time_to_vdv_limit_s"] is None


# --- published numbers ----------------------------------------------------------------------

def test_hse_hav_ready_reckoner_example():
    # HSE hand-arm ready reckoner: 5 m/s^2 for 3 h = 150 points; 2.5 m/s^2 A(8) = 100 points,
    # 5 m/s^2 A(8) = 400 points, points proportional to time: so points = 100 (A(8) / 2.5)^2
    # and 150 points is A(8) = 2.5 sqrt(1.5) = 3.0619 m/s^2. Only the time normalisation
    # a sqrt(T / 8 h) is used (hand-arm, Directive Annex A); k = 1.
    d = daily_exposure([PartialExposure(5.0, 3 * H)])
    assert 100.0 * (d.a8_m_s2 / 2.5) ** 2 == pytest.approx(150.0, rel=1e-14)
    assert 100.0 * (5.0 / 2.5) ** 2 == 400.0
    # points add up over tools: 5 m/s^2 for 1 h + 5 m/s^2 for 2 h is again 150 points
    d2 = daily_exposure([PartialExposure(5.0, 1 * H), PartialExposure(5.0, 2 * H)])
    assert d2.a8_m_s2 == pytest.approx(d.a8_m_s2, rel=1e-15)


def test_hse_wbv_calculator_points():
    # HSE Whole-Body Vibration Calculator v1.06: EAV 0.5 m/s^2 A(8) = 100 points, ELV 1.15 m/s^2
    # A(8) = 529 points, i.e. points = 100 (A(8) / 0.5)^2 (529 = 100 * 2.3^2). A(8)^2 grows in
    # proportion to the time at a given magnitude (SI 2005/1093 Schedule 2 Part I), so at any
    # one magnitude the limit is reached after 529 / 100 = 5.29 times the action value's time.
    assert 100.0 * (LIMIT_A8_M_S2 / ACTION_A8_M_S2) ** 2 == pytest.approx(529.0, rel=1e-14)
    d = daily_exposure([PartialExposure(0.8, 6 * H)])
    assert d.time_to_a8_limit_s / d.time_to_a8_action_s == pytest.approx(5.29, rel=1e-14)


# --- errors ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, field", [
    (dict(aw_m_s2=-0.1, duration_s=60.0), "aw_m_s2"),
    (dict(aw_m_s2=math.nan, duration_s=60.0), "aw_m_s2"),
    (dict(aw_m_s2=math.inf, duration_s=60.0), "aw_m_s2"),
    (dict(aw_m_s2="0.5", duration_s=60.0), "aw_m_s2"),
    (dict(aw_m_s2=True, duration_s=60.0), "aw_m_s2"),
    (dict(aw_m_s2=0.5, duration_s=0.0), "duration_s"),
    (dict(aw_m_s2=0.5, duration_s=-1.0), "duration_s"),
    (dict(aw_m_s2=0.5, duration_s=math.nan), "duration_s"),
    (dict(aw_m_s2=0.5, duration_s=60.0, vdv_m_s175=math.nan), "vdv_m_s175"),
    (dict(aw_m_s2=0.5, duration_s=60.0, vdv_m_s175=-2.0), "vdv_m_s175"),
    (dict(aw_m_s2=0.5, duration_s=60.0, label=3), "label"),
])
def test_partial_exposure_rejects_bad_fields(kwargs, field):
    with pytest.raises(ComfortInputError) as err:
        PartialExposure(**kwargs)
    msg = str(err.value)
    assert f"PartialExposure.{field}" in msg and "\n" not in msg
    assert isinstance(err.value, ValueError)


def test_daily_exposure_rejects_bad_input():
    with pytest.raises(ComfortInputError, match="at least one"):
        daily_exposure([])
    with pytest.raises(ComfortInputError, match=r"parts\[1\] must be a PartialExposure"):
        daily_exposure([PartialExposure(0.5, 60.0), (0.5, 60.0)])
    with pytest.raises(ComfortInputError, match="daily_exposure.k"):
        daily_exposure([PartialExposure(0.5, 60.0)], k=0.0)
    with pytest.raises(ComfortInputError, match="daily_exposure.k"):
        daily_exposure([PartialExposure(0.5, 60.0)], k=math.nan)


def test_frozen_and_as_dict():
    p = PartialExposure(np.float64(0.5), 60, 1.0, "x")
    assert type(p.aw_m_s2) is float and type(p.duration_s) is float
    with pytest.raises(AttributeError):
        p.aw_m_s2 = 1.0                      # frozen
    d = daily_exposure([p])
    assert isinstance(d, DailyExposure)
    out = d.as_dict()
    assert set(out) == set(DailyExposure.__dataclass_fields__)
    assert out["partial_a8_m_s2"] == [d.a8_m_s2] and out["labels"] == ["x"]
    import json
    json.dumps(out, allow_nan=False)         # JSON-ready

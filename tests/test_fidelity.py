"""The paper's claims that our implementation reproduces (docs/fidelity.md).

Only claims we DO reproduce are asserted here; the ones we do not (B passive "a little
uncomfortable at 87 km/h", the D40 saturation with our own LQR, "no loss of contact" on D60,
...) are documented with numbers in docs/fidelity.md. Where the road's randomness matters a
claim is checked over several seeds (250 m roads, as the paper), as a distribution or a
seed mean, never on one draw. The tolerances are stated beside each assertion.

``lqr-paper`` is the gain printed in eq. (22); we reproduce it exactly as Bryson's rule with
q_i = alpha_i / y_i,max^2 (see test_printed_gain_is_brysons_rule_with_unsquared_alpha), so it
is the controller the paper's figures were computed with. ``lqr`` is eq. (18) as printed.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from scipy import signal

from seat_control.comfort.bands import classify
from seat_control.lqr import PAPER_K, PAPER_WEIGHTS, BrysonWeights, design_lqr
from seat_sim.model import FA, continuous_model
from seat_sim.params import TABLE1
from seat_sim.tyre import dynamic_tyre_force_n
from seat_study.engine import PAPER_SCENARIOS, Scenario, run_scenario

FS_HZ = 1000.0
DISTANCE_M = 250.0


def _plant(wear=1.0, driver_kg=80.0):
    if wear == 1.0 and driver_kg == 80.0:
        return TABLE1
    return TABLE1.with_(k1=TABLE1.k1 * wear, c1=TABLE1.c1 * wear, m1=20.0 + driver_kg)


def _scenario(cls, v, ctrl, seed, wear=1.0, driver_kg=80.0, guard=True):
    kw = {} if guard else {"stroke_limit_m": 0.0}
    return Scenario(road_class=cls, speed_kmh=float(v), seed=seed, controller=ctrl,
                    distance_m=DISTANCE_M, plant=_plant(wear, driver_kg), design=TABLE1, **kw)


@lru_cache(maxsize=None)
def summary(cls, v, ctrl, seed, wear=1.0, driver_kg=80.0, guard=True) -> dict:
    """The engine's per-run summary (aw_rms, z1_rms, u_max_abs, ...), cached for the session.

    ``guard=False`` switches the core's stroke guard off (``stroke_limit_m = 0``): the
    paper's loop has only the +-1 saturation, no end-stop logic.
    """
    return run_scenario(_scenario(cls, v, ctrl, seed, wear, driver_kg, guard)).summary


def mean_aw(cls, v, ctrl, seeds, **kw) -> float:
    return float(np.mean([summary(cls, v, ctrl, s, **kw)["aw_rms"] for s in seeds]))


def crossing_kmh(speeds, aw, threshold) -> float:
    """Speed where aw rises through threshold; aw^2 interpolated linearly in speed."""
    a2 = np.asarray(aw) ** 2
    assert a2[0] < threshold**2 <= a2[-1], f"no crossing of {threshold} in {aw}"
    i = int(np.argmax(a2 >= threshold**2))
    return speeds[i - 1] + (threshold**2 - a2[i - 1]) * (speeds[i] - speeds[i - 1]) / (
        a2[i] - a2[i - 1])


# ------------------------------------------------------------------------- eq. (22)
def test_printed_gain_is_brysons_rule_with_unsquared_alpha():
    # Eq. (22) is reproduced to every printed decimal on the model built from eqs. (1)-(4)
    # when eq. (18) is applied as q_i = alpha_i / y_max^2 (alpha not squared). This also
    # shows the paper's MATLAB model used the correct A and B, not the printed eq. (9).
    w = BrysonWeights(alpha=tuple(np.sqrt(PAPER_WEIGHTS.alpha)))
    K = design_lqr(TABLE1, w).K
    np.testing.assert_allclose(K, PAPER_K, atol=5e-5, rtol=0)
    # and eq. (18) as printed (alpha squared) does not give it: 10 % to 50 % off per gain
    K_sq = design_lqr(TABLE1, PAPER_WEIGHTS).K
    assert np.all(np.abs(K_sq - PAPER_K) / np.abs(PAPER_K) > 0.09)
    ss = continuous_model(TABLE1)
    assert np.all(np.linalg.eigvals(ss.A - ss.B @ PAPER_K[None, :]).real < 0)


# ------------------------------------------------------------------------- Fig. 8, 10
@pytest.mark.parametrize("ctrl", ["lqr", "lqr-paper"])
def test_active_seat_beats_passive_in_every_scenario_for_every_seed(ctrl):
    # Section 3.2 / Fig. 8 and Fig. 10: lower weighted RMS acceleration, lower RMS
    # displacement and lower RMS velocity in all 14 scenarios, for each seed (not on average).
    # "Significantly": at least 25 % lower aw_rms (ours: 32 % lqr, 43 % lqr-paper).
    for cls, v in PAPER_SCENARIOS:
        for seed in range(3):
            p, a = summary(cls, v, "passive", seed), summary(cls, v, ctrl, seed)
            where = f"{cls} {v} km/h seed {seed} {ctrl}"
            assert a["aw_rms"] < 0.75 * p["aw_rms"], where
            assert a["z1_rms"] < p["z1_rms"], where
            assert a["z1dot_rms"] < p["z1dot_rms"], where


def test_rms_grows_with_speed_and_roughness():
    # Section 3.2: "RMS values ... increase with the bus velocity for both suspension systems"
    # and with poorer roads (seed mean, 4 seeds; consecutive paper speeds differ by >= 7 %).
    seeds = range(4)
    for ctrl in ("passive", "lqr-paper"):
        for cls in "ABCD":
            speeds = [v for c, v in PAPER_SCENARIOS if c == cls]
            aw = [mean_aw(cls, v, ctrl, seeds) for v in speeds]
            assert np.all(np.diff(aw) > 0), (cls, ctrl, aw)
        at40 = [mean_aw(cls, 40, ctrl, seeds) for cls in "ABCD"]
        assert np.all(np.diff(at40) > 0), (ctrl, at40)


# ------------------------------------------------------------------------- section 3.2 bands
def test_d_road_passive_is_uncomfortable_and_active_fairly_uncomfortable():
    # "For the D-road class and for both bus speeds (40 and 60 km/h), the driver feels
    # uncomfortable with the passive seat, and fairly uncomfortable with the active seat."
    # Seed mean over 12 seeds, classified with the overlapping Table 4 bands. Margins: passive
    # 0.88 / 1.07 vs the 0.8 onset; lqr 0.60 / 0.73 inside [0.5, 1.0). (With lqr-paper the
    # D40 mean is 0.505, too close to 0.5 to assert; D60 is 0.62.)
    seeds = range(12)
    for v in (40, 60):
        assert "uncomfortable" in classify(mean_aw("D", v, "passive", seeds)), v
        assert "fairly uncomfortable" in classify(mean_aw("D", v, "lqr", seeds)), v
    assert "fairly uncomfortable" in classify(mean_aw("D", 60, "lqr-paper", seeds))


def test_b_road_active_seat_is_comfortable_even_at_120_kmh():
    # "For the B-road class, vertical vibrations have no effect on the driver's ride comfort
    # in the case of the active seat ... comfortable even at 120 km/h" (ours: 0.18 lqr, 0.15
    # lqr-paper at 120 km/h, vs the 0.315 limit; every seed, not only the mean).
    for ctrl in ("lqr", "lqr-paper"):
        for v in (40, 60, 80, 100, 120):
            for seed in range(3):
                aw = summary("B", v, ctrl, seed)["aw_rms"]
                assert classify(aw) == ["comfortable"], (ctrl, v, seed, aw)


@pytest.mark.slow          # ~2 s of CPU (make check stays under a minute)
def test_c_road_comfort_onsets_match_the_paper_with_the_printed_gain():
    # "For the C-road class, the driver gets fairly uncomfortable for the passive seat at
    # 50 km/h, while he feels a little uncomfortable for the active seat at 63 km/h."
    # Speed where the seed-mean curve (8 seeds) crosses the band's lower bound, aw^2
    # interpolated in speed. Tolerance +-10 km/h: the per-seed crossing speeds spread by about
    # that much (P10-P90 45-62 and 54-75 km/h over 20 seeds). Ours: 51 and 66 km/h.
    speeds = [30, 40, 50, 60, 70, 80, 90]
    seeds = range(8)
    passive = [mean_aw("C", v, "passive", seeds) for v in speeds]
    active = [mean_aw("C", v, "lqr-paper", seeds) for v in speeds]
    assert crossing_kmh(speeds, passive, 0.5) == pytest.approx(50, abs=10)
    assert crossing_kmh(speeds, active, 0.315) == pytest.approx(63, abs=10)


# ------------------------------------------------------------------------- section 3.3
def test_d_road_command_saturates_and_force_stays_within_ka():
    # Fig. 11/12: on the D road at 40 and 60 km/h the (printed-K) command reaches the +-1
    # saturation and Fa reaches +-650 N. Over 8 seeds: saturation in at least half of them
    # (ours 20 seeds: 13/20 at 40, 16/20 at 60); |u| <= 1 and |Fa| <= ka always; Fa comes
    # within 1 % of +ka and of -ka in some run.
    for v in (40, 60):
        n_sat, fa_hi, fa_lo = 0, -np.inf, np.inf
        for seed in range(8):
            r = run_scenario(_scenario("D", v, "lqr-paper", seed))
            u, fa = r.trajectory.u, r.trajectory.x[:, FA]
            assert np.max(np.abs(u)) <= 1.0
            assert np.max(np.abs(fa)) <= TABLE1.ka * (1 + 1e-12)
            n_sat += bool(np.max(np.abs(u)) == 1.0)
            fa_hi, fa_lo = max(fa_hi, fa.max()), min(fa_lo, fa.min())
        assert n_sat >= 4, (v, n_sat)
        assert fa_hi >= 0.99 * TABLE1.ka and fa_lo <= -0.99 * TABLE1.ka, (v, fa_hi, fa_lo)


def test_command_grows_with_road_roughness_and_b100_stays_within_0_3():
    # "Actuator signal value increases with bus velocity and with poorer road quality. For
    # B-road class and 100 km/h signal values are in the range +-0.3." Per-seed max |u|
    # (6 seeds): the median rises A120 < B100 < C80 < D60 for both gains, and with the
    # printed K the B100 median is within 0.3 (ours 20 seeds: 0.21, P90 0.27).
    seeds = range(6)
    for ctrl in ("lqr", "lqr-paper"):
        med = [np.median([summary(c, v, ctrl, s)["u_max_abs"] for s in seeds])
               for c, v in (("A", 120), ("B", 100), ("C", 80), ("D", 60))]
        assert np.all(np.diff(med) > 0), (ctrl, med)
        if ctrl == "lqr-paper":
            assert med[1] <= 0.3, med


# ------------------------------------------------------------------------- Fig. 7
@pytest.mark.parametrize("cls,v", [("B", 100), ("D", 60)])
def test_seat_acceleration_psd_peaks_near_1_3_hz_and_lies_below_4_hz(cls, v):
    # Fig. 7: "The maximum value of the PSD for both suspension systems is about 1.3 Hz" and
    # "vibration intensities are distributed in the frequency range 0-4 Hz". Welch PSD
    # (Hann, 8192 samples = 0.122 Hz bins) averaged over 5 seeds. Tolerance: peak within
    # 1.3 +- 0.2 Hz (the body mode is 2.14 Hz, the wheel mode 9.5 Hz; ours 1.34 Hz), and at
    # least 90 % of the raw power below 4 Hz (ours 97-99 %).
    for ctrl in ("passive", "lqr", "lqr-paper"):
        psd = []
        for seed in range(5):
            acc = run_scenario(_scenario(cls, v, ctrl, seed)).trajectory.accel
            f, p = signal.welch(acc, fs=FS_HZ, nperseg=8192, noverlap=4096)
            psd.append(p)
        p = np.mean(psd, axis=0)
        assert f[np.argmax(p)] == pytest.approx(1.3, abs=0.2), (ctrl, f[np.argmax(p)])
        assert p[f < 4.0].sum() / p.sum() > 0.90, ctrl


# ------------------------------------------------------------------------- section 3.1
def test_tyre_keeps_contact_on_a_b_c_and_d40_and_the_active_seat_does_not_change_it():
    # Section 3.1: "the total forces have positive values, meaning that contact has not been
    # lost" -- true in our runs for A, B, C and D at 40 km/h (the fastest speed of each class,
    # 6 seeds; ours: min 3.8 kN on D40 over 20 seeds). NOT for D60: 2 of 20 seeds dip below
    # zero for 5-33 ms (docs/fidelity.md), so D60 is not asserted.
    # "Active seat suspension does not have an influence on vertical tyre forces": the
    # difference is under 3 % of the dynamic tyre force (ours 1.3-1.9 %).
    for cls, v in (("A", 120), ("B", 100), ("C", 80), ("D", 40)):
        for seed in range(6):
            for ctrl in ("passive", "lqr-paper"):
                assert summary(cls, v, ctrl, seed)["tyre_force_min"] > 0, (cls, v, ctrl, seed)
    for seed in range(3):
        rp = run_scenario(_scenario("D", 60, "passive", seed))
        ra = run_scenario(_scenario("D", 60, "lqr-paper", seed))
        zdyn = dynamic_tyre_force_n(rp.trajectory.x, rp.trajectory.zeta)
        diff = np.abs(ra.tyre_force_n - rp.tyre_force_n)
        assert diff.max() < 0.03 * np.abs(zdyn).max(), seed


# ------------------------------------------------------------------------- Fig. 13, 14
@pytest.mark.parametrize("cls,v", [("B", 100), ("D", 60)])
def test_active_seat_is_robust_to_seat_wear(cls, v):
    # Fig. 13: wear (k1, c1 scaled by 100, 75, 50 %) makes the passive seat worse, step by
    # step; the active seat (controller designed on the nominal plant) does not get worse,
    # and stays better than the passive seat at every wear level. Seed means over 5 seeds.
    # Note: the active seat actually IMPROVES with wear here (D60 lqr 0.73 -> 0.39), so the
    # magnitude |change| is larger for active than passive; the claim we reproduce is the
    # direction: passive degrades, active does not.
    # The paper's loop, i.e. without the core's stroke guard: the worn seat needs up to
    # 8 cm of stroke, and with the guard's 5 cm end stops the D60 active seat DOES get worse
    # with wear (docs/fidelity.md, "Stroke guard").
    seeds, wears = range(5), (1.0, 0.75, 0.5)
    passive = [mean_aw(cls, v, "passive", seeds, wear=w) for w in wears]
    assert np.all(np.diff(passive) > 0), passive
    for ctrl in ("lqr", "lqr-paper"):
        active = [mean_aw(cls, v, ctrl, seeds, wear=w, guard=False) for w in wears]
        assert active[-1] <= active[0], (ctrl, active)
        assert np.all(np.array(active) < np.array(passive)), (ctrl, active, passive)


@pytest.mark.parametrize("cls,v", [("C", 80), ("D", 60)])
def test_driver_mass_raises_passive_rms_but_hardly_changes_active(cls, v):
    # Fig. 14: "The RMS value increases slightly with driver's mass for the passive seat ...
    # does not change ... for the active seat", and active < passive at every mass.
    # Driver 50 -> 80 -> 120 kg (seat 20 kg), 8 seeds, the paper's loop (no stroke guard).
    # Passive: rises at each step and by more than 4 % overall (ours +5 to +8 %). Active:
    # overall change within +-3.5 % (ours -2.2 to +1.7 % on these seeds, -3 to +1 % over 20).
    seeds, masses = range(8), (50.0, 80.0, 120.0)
    passive = [mean_aw(cls, v, "passive", seeds, driver_kg=m) for m in masses]
    assert np.all(np.diff(passive) > 0), passive
    rise = passive[-1] / passive[0] - 1
    assert rise > 0.04, rise
    for ctrl in ("lqr", "lqr-paper"):
        active = [mean_aw(cls, v, ctrl, seeds, driver_kg=m, guard=False) for m in masses]
        change = active[-1] / active[0] - 1
        assert abs(change) < 0.035, (ctrl, change, rise)
        assert np.all(np.array(active) < np.array(passive)), (ctrl, active, passive)

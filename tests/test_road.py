"""Tests of the ISO 8608 road core (road_profile): PSD, synthesis, time base, CSV roads.

Reference values come from closed forms (eq. 23 and its band integral), from an independent
re-implementation of eq. (24) written here with a plain numpy outer product, and from
scipy.signal.welch; never from the package's own formulas.
"""
from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.signal import welch

import road_profile as rp
from road_profile import (MeasuredRoad, Road, RoadClass, RoadError, RoadSpec, SyntheticRoad,
                          n_samples_for, road_class, road_time_series, speed_ms)
from road_profile import synthesis as _synthesis

TWO_PI = 2.0 * math.pi


def reference_road(cls_phi_n0_m3: float, seed: int, n_min: float = 0.011,
                   n_max: float = 2.83, n_h: int = 1000):
    """Eq. (24) written out directly: returns (n_i, A_i, beta_i) built without the package."""
    dn = (n_max - n_min) / n_h
    n = n_min + (np.arange(1, n_h + 1) - 0.5) * dn
    phi = cls_phi_n0_m3 * (n / 0.1) ** -2.0
    amp = np.sqrt(2.0 * dn * phi)
    beta = np.random.default_rng(seed).uniform(0.0, TWO_PI, n_h)
    return n, amp, beta


def reference_sum(x, n, amp, beta, fn=np.cos):
    """Plain outer-product sum_i A_i fn(2 pi n_i x + beta_i), chunked to bound memory."""
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    for s in range(0, x.size, 2000):
        xs = x[s:s + 2000]
        out[s:s + 2000] = (amp * fn(TWO_PI * np.outer(xs, n) + beta)).sum(axis=1)
    return out


# ================================================================ iso8608: eq. (23), classes
class TestRoadClasses:
    def test_paper_table3_values(self):
        expected = {"A": 8e-6, "B": 16e-6, "C": 128e-6, "D": 512e-6}
        for name, phi in expected.items():
            rc = road_class(name)
            assert rc.phi_n0_m3 == phi
            assert rc.n0_cycles_m == 0.1 and rc.waviness == 2.0
            assert rc.source == "paper Table 3"

    def test_iso_classes_geometric_means(self):
        expected = dict(zip("ABCDEFGH", [16, 64, 256, 1024, 4096, 16384, 65536, 262144]))
        for letter, micro in expected.items():
            assert road_class(f"ISO-{letter}").phi_n0_m3 == pytest.approx(micro * 1e-6,
                                                                          rel=1e-15)
        assert rp.road_class_names() == ("A", "B", "C", "D", *(f"ISO-{c}" for c in "ABCDEFGH"))

    @pytest.mark.parametrize("name,canonical", [("b", "B"), (" d ", "D"), ("iso-c", "ISO-C"),
                                                ("Iso-H", "ISO-H")])
    def test_lookup_is_case_insensitive(self, name, canonical):
        assert road_class(name) is rp.ROAD_CLASSES[canonical]

    def test_roadclass_passes_through(self):
        custom = RoadClass("mine", 1e-5)
        assert road_class(custom) is custom
        assert SyntheticRoad(RoadSpec(road_class=custom)).road_class is custom

    def test_unknown_class(self):
        with pytest.raises(RoadError, match=r"unknown road class 'Z'.*A, B, C, D, ISO-A.*ISO-H"):
            road_class("Z")
        with pytest.raises(RoadError, match=r"unknown road class 'ISO-I'"):
            road_class("ISO-I")
        with pytest.raises(RoadError, match=r"road class must be a name \(str\), got 3"):
            road_class(3)

    def test_psd_closed_form(self):
        rc = road_class("C")
        assert rc.psd_m3(0.1) == pytest.approx(128e-6, rel=1e-15)
        assert rc.psd_m3(0.2) == pytest.approx(128e-6 / 4, rel=1e-15)
        np.testing.assert_allclose(rp.psd_m3([0.05, 1.0], "C"), [512e-6, 1.28e-6], rtol=1e-14)

    @pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
    def test_psd_bad_frequency(self, bad):
        with pytest.raises(RoadError, match=r"n_cycles_m must be finite and > 0"):
            road_class("A").psd_m3([0.1, bad])

    @pytest.mark.parametrize("w", [2.0, 2.5, 1.0])
    def test_variance_integral_matches_quadrature(self, w):
        rc = RoadClass("t", 64e-6, waviness=w)
        num, _ = quad(lambda n: 64e-6 * (n / 0.1) ** -w, 0.011, 2.83, limit=200)
        assert rc.variance_m2(0.011, 2.83) == pytest.approx(num, rel=1e-10)

    def test_variance_w2_formula(self):
        rc = road_class("D")
        assert rc.variance_m2(0.011, 2.83) == pytest.approx(
            512e-6 * 0.1**2 * (1 / 0.011 - 1 / 2.83), rel=1e-14)
        with pytest.raises(RoadError, match=r"0 < n_min < n_max"):
            rc.variance_m2(2.0, 1.0)

    @pytest.mark.parametrize("kw,match", [
        (dict(name="x", phi_n0_m3=0.0), r"phi_n0_m3 must be a finite number > 0 m\^3, got 0.0"),
        (dict(name="x", phi_n0_m3=float("nan")), r"phi_n0_m3 .* got nan"),
        (dict(name="x", phi_n0_m3=1e-6, n0_cycles_m=-0.1), r"n0_cycles_m .* got -0.1"),
        (dict(name="x", phi_n0_m3=1e-6, waviness=0), r"waviness must be .* got 0"),
        (dict(name="", phi_n0_m3=1e-6), r"name must be a non-empty str"),
    ])
    def test_roadclass_validation(self, kw, match):
        with pytest.raises(RoadError, match=match):
            RoadClass(**kw)


# ================================================================ RoadSpec validation
class TestRoadSpec:
    def test_defaults(self):
        s = RoadSpec()
        assert (s.road_class, s.seed, s.n_min_cycles_m, s.n_max_cycles_m, s.n_harmonics) == (
            "B", 0, 0.011, 2.83, 1000)
        assert s.delta_n_cycles_m == pytest.approx(2.819e-3)
        assert s.period_m == pytest.approx(1000 / 2.819, rel=1e-12)

    def test_frozen_and_hashable(self):
        s = RoadSpec()
        with pytest.raises(FrozenInstanceError):
            s.seed = 3  # type: ignore[misc]
        assert hash(s) == hash(RoadSpec()) and s == RoadSpec()
        assert RoadSpec(seed=np.int64(4)).seed == 4

    @pytest.mark.parametrize("kw,match", [
        (dict(road_class="Q"), r"unknown road class 'Q'"),
        (dict(seed=-1), r"RoadSpec.seed must be an integer >= 0, got -1"),
        (dict(seed=1.5), r"RoadSpec.seed must be an integer >= 0, got 1.5"),
        (dict(seed=True), r"RoadSpec.seed must be an integer >= 0, got True"),
        (dict(seed="7"), r"RoadSpec.seed must be an integer >= 0, got '7'"),
        (dict(n_min_cycles_m=0.0), r"RoadSpec.n_min_cycles_m must be a finite number > 0 "
                                   r"cycles/m, got 0.0"),
        (dict(n_min_cycles_m=-0.01), r"RoadSpec.n_min_cycles_m .* got -0.01"),
        (dict(n_min_cycles_m=float("nan")), r"RoadSpec.n_min_cycles_m .* got nan"),
        (dict(n_max_cycles_m=float("inf")), r"RoadSpec.n_max_cycles_m .* got inf"),
        (dict(n_max_cycles_m="high"), r"RoadSpec.n_max_cycles_m .* got 'high'"),
        (dict(n_min_cycles_m=3.0), r"n_min_cycles_m must be < n_max_cycles_m, got "
                                   r"n_min_cycles_m=3.0 >= n_max_cycles_m=2.83"),
        (dict(n_min_cycles_m=1.0, n_max_cycles_m=1.0), r"must be < n_max_cycles_m"),
        (dict(n_harmonics=0), r"RoadSpec.n_harmonics must be an integer >= 1, got 0"),
        (dict(n_harmonics=10.0), r"RoadSpec.n_harmonics must be an integer >= 1, got 10.0"),
    ])
    def test_bad_field(self, kw, match):
        with pytest.raises(RoadError, match=match):
            RoadSpec(**kw)

    def test_road_needs_a_spec(self):
        with pytest.raises(RoadError, match=r"spec must be a RoadSpec, got str"):
            SyntheticRoad("B")  # type: ignore[arg-type]


# ================================================================ synthesis: eq. (24)
class TestSynthesis:
    def test_matches_independent_outer_product(self):
        # Arbitrary, unsorted, non-uniform distances, including negative and far ones.
        x = np.concatenate([np.random.default_rng(9).uniform(-50, 2000, 1500),
                            [0.0, 1e-9, 354.7, 1999.999]])
        for cls, seed in (("B", 0), ("D", 11), ("ISO-E", 3)):
            n, amp, beta = reference_road(road_class(cls).phi_n0_m3, seed)
            road = SyntheticRoad(RoadSpec(cls, seed=seed))
            np.testing.assert_allclose(road.n_cycles_m, n, rtol=0, atol=1e-15)
            np.testing.assert_array_equal(road.phases_rad, beta)
            np.testing.assert_allclose(road.amplitudes_m, amp, rtol=1e-14)
            np.testing.assert_allclose(road.elevation_m(x), reference_sum(x, n, amp, beta),
                                       rtol=0, atol=1e-12)

    def test_numpy_fallback_matches_kernel(self):
        road = SyntheticRoad(RoadSpec("C", seed=5))
        x = np.linspace(0.0, 500.0, 3001)
        out = np.empty_like(x)
        _synthesis._horner_numpy(x, road._c_re, road._c_im, float(road.n_cycles_m[0]),
                                 road.delta_n_cycles_m, out)
        np.testing.assert_allclose(out, road.elevation_m(x), rtol=0, atol=1e-13)

    def test_golden_values_seed0(self):
        # Regression guard for "same seed, same road on any machine": values recorded from this
        # implementation (numpy PCG64 stream); a change here means every stored road changed.
        np.testing.assert_allclose(np.random.default_rng(0).uniform(0, TWO_PI, 3),
                                   [4.00214832, 1.69511992, 0.25744424], atol=1e-8)
        z = SyntheticRoad().elevation_m(np.array([0.0, 123.456, 1000.0]))
        np.testing.assert_allclose(z, [0.0030584199930666894, 0.0024544802180233756,
                                       -0.00038748545409103606], rtol=0, atol=1e-14)

    def test_same_seed_same_road_different_seed_differs(self):
        x = np.linspace(0.0, 250.0, 5001)
        a = SyntheticRoad(RoadSpec("B", seed=42)).elevation_m(x)
        b = SyntheticRoad(RoadSpec("B", seed=42)).elevation_m(x)
        c = SyntheticRoad(RoadSpec("B", seed=43)).elevation_m(x)
        np.testing.assert_array_equal(a, b)
        assert np.sqrt(np.mean((a - c) ** 2)) > 1e-3  # RMS of class B is 3.8 mm

    def test_chunked_equals_whole(self):
        road = SyntheticRoad(RoadSpec("D", seed=7))
        x = np.arange(25_000) * 0.01
        whole = road.elevation_m(x)
        by_100 = np.concatenate([road.elevation_m(x[s:s + 100]) for s in range(0, x.size, 100)])
        np.testing.assert_allclose(by_100, whole, rtol=0, atol=1e-12)
        ragged = np.concatenate([road.elevation_m(x[s:e]) for s, e in
                                 zip([0, 1, 514, 1025, 9999], [1, 514, 1025, 9999, 25_000])])
        np.testing.assert_allclose(ragged, whole, rtol=0, atol=1e-12)

    def test_shapes_and_inputs(self):
        road = SyntheticRoad()
        x = np.linspace(0.0, 10.0, 12).reshape(3, 4)
        z = road.elevation_m(x)
        assert z.shape == (3, 4) and z.dtype == np.float64
        np.testing.assert_array_equal(z.ravel(), road.elevation_m(x.ravel()))
        assert road.elevation_m(2.5).shape == ()
        assert road.elevation_m(2.5) == road.elevation_m([2.5])[0]
        assert road.elevation_m(np.array([], dtype=float)).shape == (0,)
        assert road.elevation_m(np.arange(3)).dtype == np.float64  # integer distances accepted
        for bad in (float("nan"), float("inf")):
            with pytest.raises(RoadError, match=r"x_m must be finite"):
                road.elevation_m([0.0, bad])

    def test_road_protocol_and_values(self):
        road = SyntheticRoad()
        assert isinstance(road, Road)
        assert road.length_m == math.inf
        assert "class B" in road.describe() and "seed 0" in road.describe()
        for arr in (road.n_cycles_m, road.amplitudes_m, road.phases_rad):
            assert not arr.flags.writeable
        assert np.all((road.phases_rad >= 0) & (road.phases_rad < TWO_PI))

    def test_classes_scale_with_sqrt_phi(self):
        # Same seed -> same phases: zeta_D = sqrt(512/8) zeta_A = 8 zeta_A exactly.
        x = np.linspace(0, 250, 2001)
        za = SyntheticRoad(RoadSpec("A", seed=1)).elevation_m(x)
        zd = SyntheticRoad(RoadSpec("D", seed=1)).elevation_m(x)
        np.testing.assert_allclose(zd, 8.0 * za, rtol=0, atol=1e-15)

    def test_quasi_periodicity(self):
        # n_i = dn (c + i), c = n_min/dn - 1/2: zeta(x+L) = cos(2 pi c) zeta - sin(2 pi c) zeta_q.
        spec = RoadSpec("C", seed=2)
        road = SyntheticRoad(spec)
        L = spec.period_m
        c = spec.n_min_cycles_m / spec.delta_n_cycles_m - 0.5
        assert c == pytest.approx(3.4021, abs=1e-4)
        x = np.linspace(0.0, 60.0, 601)
        n, amp, beta = reference_road(128e-6, 2)
        zq = reference_sum(x, n, amp, beta, fn=np.sin)
        expected = math.cos(TWO_PI * c) * road.elevation_m(x) - math.sin(TWO_PI * c) * zq
        np.testing.assert_allclose(road.elevation_m(x + L), expected, rtol=0, atol=1e-12)

    def test_exactly_periodic_when_c_is_integer(self):
        # n_min = dn/2 gives c = 0 and n_i = i dn, all multiples of 1/L: exact period L = 50 m.
        spec = RoadSpec("B", seed=8, n_min_cycles_m=0.01, n_max_cycles_m=2.01, n_harmonics=100)
        assert spec.delta_n_cycles_m == pytest.approx(0.02)
        road = SyntheticRoad(spec)
        x = np.linspace(0.0, 50.0, 501)
        np.testing.assert_allclose(road.elevation_m(x + 50.0), road.elevation_m(x),
                                   rtol=0, atol=1e-12)


# ================================================================ statistics vs eq. (23)
class TestStatistics:
    def test_discrete_variance_vs_band_integral(self):
        # Midpoint rule of the band integral: -0.54 % for the defaults (1/n^2 is convex).
        for cls in ("A", "D", "ISO-C"):
            road = SyntheticRoad(RoadSpec(cls))
            exact = road.road_class.phi_n0_m3 * 0.1**2 * (1 / 0.011 - 1 / 2.83)
            assert road.variance_m2 == pytest.approx(exact, rel=0.01)
            assert road.variance_m2 < exact

    def test_sample_variance_across_seeds(self):
        # Mean square over one envelope period L = 354.7 m, 50 seeds (found: 0.967..1.015 of the
        # analytic integral, mean 0.996).
        cls = road_class("C")
        exact = cls.variance_m2(0.011, 2.83)
        x = np.arange(0.0, RoadSpec().period_m, 0.05)
        ratios = np.array([np.mean(SyntheticRoad(RoadSpec("C", seed=s)).elevation_m(x) ** 2)
                           for s in range(50)]) / exact
        assert np.all(np.abs(ratios - 1.0) < 0.05), ratios
        assert abs(ratios.mean() - 1.0) < 0.02

    def test_welch_psd_matches_eq23_in_octave_bands(self):
        # Independent estimate: scipy Welch (Hann, 102.4 m segments) of 1250 m at dx = 0.05 m,
        # averaged over 8 seeds, integrated over octave bands inside the ISO band (away from
        # its edges 0.011 and 2.83 cycles/m). Found: within 2 % in every band; asserted +-10 %.
        dx = 0.05
        x = np.arange(25_000) * dx
        psd = np.mean([welch(SyntheticRoad(RoadSpec("C", seed=s)).elevation_m(x), fs=1 / dx,
                             nperseg=2048)[1] for s in range(8)], axis=0)
        f = np.fft.rfftfreq(2048, dx)
        edges = [0.04, 0.08, 0.16, 0.32, 0.64, 1.28, 2.56]
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = (f >= lo) & (f < hi)
            ratio = psd[m].sum() / (128e-6 * (f[m] / 0.1) ** -2.0).sum()
            assert ratio == pytest.approx(1.0, abs=0.10), (lo, hi, ratio)

    @pytest.fixture(scope="class")
    @classmethod
    def peaks_250m(cls):
        """max |zeta| over 250 m (dx 2.5 cm) for seeds 0..49, paper classes A and D [m]."""
        x = np.linspace(0.0, 250.0, 10_001)
        return {c: np.array([np.abs(SyntheticRoad(RoadSpec(c, seed=s)).elevation_m(x)).max()
                             for s in range(50)]) for c in ("A", "D")}

    def test_fig3a_d_road_amplitude_is_typical(self, peaks_250m):
        # Paper: D road within about +-0.060 m over 250 m. Found: median 60.4 mm,
        # P10..P90 = 53.6..73.5 mm; 0.060 m is at the 48th percentile.
        p10, p50, p90 = np.percentile(peaks_250m["D"], [10, 50, 90])
        assert p10 <= 0.060 <= p90
        assert p50 == pytest.approx(0.060, rel=0.15)

    def test_fig3a_a_road_amplitude_is_an_upper_envelope(self, peaks_250m):
        # Paper: A road within about +-0.010 m. Found: median 7.5 mm, P10..P90 = 6.7..9.2 mm,
        # 49 of 50 seeds inside +-0.010 m. So 0.010 m is NOT central for Table 3's A (8e-6):
        # it is an envelope that >= 90 % of realisations respect. (The paper's A/D ratio is 6;
        # eq. 24 gives sqrt(512/8) = 8, see test_classes_scale_with_sqrt_phi.)
        peaks = peaks_250m["A"]
        p10, p50, p90 = np.percentile(peaks, [10, 50, 90])
        assert p90 < 0.010
        assert np.mean(peaks <= 0.010) >= 0.90
        assert 0.006 < p50 < 0.009


# ================================================================ time base
class TestTimebase:
    def test_speed(self):
        assert speed_ms(36.0) == 10.0
        assert speed_ms(3.6) == pytest.approx(1.0, rel=1e-15)

    def test_sample_k_is_at_0p01k_metres(self):
        road = SyntheticRoad(RoadSpec("C", seed=4))
        z = road_time_series(road, 36.0, 1e-3, 25_000)
        k = np.arange(25_000)
        np.testing.assert_allclose(z, road.elevation_m(0.01 * k), rtol=0, atol=1e-12)
        # With a linear measured road z = 1e-3 x the distances themselves are visible.
        lin = MeasuredRoad([0.0, 1000.0], [0.0, 1.0])
        np.testing.assert_allclose(road_time_series(lin, 36.0, 1e-3, 500, start_index=100),
                                   1e-3 * 0.01 * np.arange(100, 600), rtol=1e-12, atol=1e-15)

    def test_chunks_tile_the_whole_series(self):
        road = SyntheticRoad(RoadSpec("B", seed=1))
        whole = road_time_series(road, 50.0, 1e-3, 3000)
        chunks = np.concatenate([road_time_series(road, 50.0, 1e-3, 100, start_index=s)
                                 for s in range(0, 3000, 100)])
        np.testing.assert_array_equal(chunks, whole)
        assert road_time_series(road, 50.0, 1e-3, 0).shape == (0,)

    @settings(max_examples=25, deadline=None)
    @given(cuts=st.lists(st.integers(0, 2000), max_size=6),
           speed_kmh=st.floats(1.0, 130.0), dt_s=st.sampled_from([1e-3, 2e-3, 1e-2]))
    def test_any_chunking_matches_whole(self, cuts, speed_kmh, dt_s):
        road = SyntheticRoad(RoadSpec("A", seed=3))
        whole = road_time_series(road, speed_kmh, dt_s, 2000)
        bounds = sorted({0, 2000, *cuts})
        parts = [road_time_series(road, speed_kmh, dt_s, e - s, start_index=s)
                 for s, e in zip(bounds[:-1], bounds[1:])]
        np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=1e-12)

    def test_n_samples_for(self):
        assert n_samples_for(distance_m=250.0, speed_kmh=36.0, dt_s=1e-3) == 25_000
        assert n_samples_for(duration_s=25.0, dt_s=1e-3) == 25_000
        assert n_samples_for(distance_m=250.0, speed_kmh=87.0, dt_s=1e-3) == math.ceil(
            250.0 / (87.0 / 3.6) / 1e-3)
        assert n_samples_for(duration_s=0.0105, dt_s=1e-3) == 11
        assert n_samples_for(duration_s=1e-6, dt_s=1e-3) == 1
        assert n_samples_for(duration_s=0.3, dt_s=0.1) == 3  # 0.3/0.1 = 2.9999999999999996

    @pytest.mark.parametrize("speed,shown", [(-5, "-5"), (0, "0"), (float("nan"), "nan"),
                                             (float("inf"), "inf"), ("fast", "'fast'"),
                                             (True, "True"), (None, "None")])
    def test_bad_speed(self, speed, shown):
        with pytest.raises(RoadError, match=rf"^speed_kmh must be > 0 km/h, got {shown}$"):
            speed_ms(speed)
        with pytest.raises(RoadError, match=r"speed_kmh must be > 0 km/h"):
            road_time_series(SyntheticRoad(), speed, 1e-3, 10)

    @pytest.mark.parametrize("kw,match", [
        (dict(dt_s=0.0), r"dt_s must be > 0 s, got 0.0"),
        (dict(dt_s=float("nan")), r"dt_s must be > 0 s, got nan"),
        (dict(n_samples=-1), r"n_samples must be an integer >= 0, got -1"),
        (dict(n_samples=1.5), r"n_samples must be an integer >= 0, got 1.5"),
        (dict(start_index=-3), r"start_index must be an integer >= 0, got -3"),
    ])
    def test_bad_series_args(self, kw, match):
        args = dict(speed_kmh=36.0, dt_s=1e-3, n_samples=10, start_index=0) | kw
        with pytest.raises(RoadError, match=match):
            road_time_series(SyntheticRoad(), **args)

    @pytest.mark.parametrize("kw,match", [
        (dict(dt_s=1e-3), r"give exactly one of distance_m or duration_s"),
        (dict(dt_s=1e-3, distance_m=1.0, duration_s=1.0), r"give exactly one of"),
        (dict(dt_s=1e-3, distance_m=250.0), r"speed_kmh is required with distance_m"),
        (dict(dt_s=1e-3, distance_m=-1.0, speed_kmh=36), r"distance_m must be > 0 m, got -1.0"),
        (dict(dt_s=1e-3, distance_m=float("inf"), speed_kmh=36), r"distance_m .* got inf"),
        (dict(dt_s=1e-3, duration_s=0), r"duration_s must be > 0 s, got 0"),
        (dict(dt_s=1e-3, duration_s=1.0, speed_kmh=-5), r"speed_kmh must be > 0 km/h, got -5"),
        (dict(dt_s=-1e-3, duration_s=1.0), r"dt_s must be > 0 s, got -0.001"),
    ])
    def test_bad_n_samples_for(self, kw, match):
        with pytest.raises(RoadError, match=match):
            n_samples_for(**kw)


# ================================================================ measured road from CSV
def write(tmp_path, text: str, name: str = "road.csv", encoding: str = "utf-8"):
    p = tmp_path / name
    p.write_text(text, encoding=encoding)
    return p


class TestMeasuredRoad:
    def test_comma_with_header(self, tmp_path):
        p = write(tmp_path, "distance_m,elevation_m\n0,0.0\n1.0, 0.002\n3.0,-0.002\n")
        road = MeasuredRoad.from_csv(p)
        assert isinstance(road, Road)
        np.testing.assert_allclose(road.elevation_m([0.0, 0.5, 1.0, 2.0, 3.0]),
                                   [0.0, 0.001, 0.002, 0.0, -0.002], rtol=0, atol=1e-15)
        assert road.length_m == 3.0 and math.isfinite(road.length_m)
        assert str(p) in road.describe() and "3 rows" in road.describe()

    def test_whitespace_comments_bom(self, tmp_path):
        p = write(tmp_path, "\ufeff# profilometer run 3\n\n0.0\t0.001\n  2.0   0.003\n"
                            "# trailing comment\n4.0 0.001\n")
        road = MeasuredRoad.from_csv(p)
        np.testing.assert_array_equal(road.distances_m, [0.0, 2.0, 4.0])
        np.testing.assert_array_equal(road.elevations_m, [0.001, 0.003, 0.001])
        assert road.elevation_m(1.0) == pytest.approx(0.002)
        assert road.elevation_m(np.zeros((2, 2))).shape == (2, 2)

    def test_past_end_raise_and_hold(self, tmp_path):
        p = write(tmp_path, "x,z\n10,0.001\n20,0.003\n")
        road = MeasuredRoad.from_csv(p)
        assert road.past_end == "raise" and road.length_m == 10.0
        assert road.elevation_m(20.0 + 5e-10) == pytest.approx(0.003)  # rounding tolerance
        with pytest.raises(RoadError, match=r"x_m = 20.5 m is outside the measured road "
                                            r".*road.csv \[10, 20\] m"):
            road.elevation_m([15.0, 20.5])
        with pytest.raises(RoadError, match=r"x_m = 0.0 m is outside"):
            road_time_series(road, 36.0, 1e-3, 10)
        held = MeasuredRoad.from_csv(p, past_end="hold")
        np.testing.assert_array_equal(held.elevation_m([0.0, 15.0, 99.0]), [0.001, 0.002, 0.003])
        with pytest.raises(RoadError, match=r"x_m must be finite"):
            held.elevation_m(float("nan"))

    def test_time_series_over_measured_road(self, tmp_path):
        x = np.arange(0.0, 250.01, 0.5)
        z = 0.005 * np.sin(TWO_PI * x / 7.0)
        p = write(tmp_path, "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(x, z)))
        road = MeasuredRoad.from_csv(p)
        n = n_samples_for(distance_m=road.length_m, speed_kmh=36.0, dt_s=1e-3)
        series = road_time_series(road, 36.0, 1e-3, n)  # [0, 250) m: stays inside
        np.testing.assert_allclose(series, np.interp(0.01 * np.arange(n), x, z), atol=1e-15)

    @pytest.mark.parametrize("text,match", [
        ("0,0\n1,0,5\n", r"road.csv line 2: expected 2 columns \(distance m, elevation m\), got 3"),
        ("0,0\n1\n", r"road.csv line 2: expected 2 columns .* got 1"),
        ("0 0\n1 0 0\n", r"line 2: expected 2 columns .* got 3"),
        ("x,z\n0,0\n1,abc\n", r"road.csv line 3: non-numeric cell 'abc' in column 2"),
        ("0,0.0O1\n1,0\n", r"road.csv line 1: non-numeric cell '0.0O1' in column 2"),
        ("0,0\n1,nan\n", r"road.csv line 2: elevation is nan \(NaN/Inf not allowed\)"),
        ("0,0\ninf,0\n", r"road.csv line 2: distance is inf \(NaN/Inf not allowed\)"),
        ("0,0\n1,0\n1,0.001\n", r"road.csv line 3: distance 1.0 m is not greater than the "
                                r"previous 1.0 m \(distances must be strictly increasing\)"),
        ("# c\n0,0\n2,0\n\n1,0\n", r"road.csv line 5: distance 1.0 m is not greater"),
        ("0,0\n", r"road.csv: needs at least 2 rows .* got 1"),
        ("distance,elevation\n", r"needs at least 2 rows .* got 0"),
        ("", r"needs at least 2 rows .* got 0"),
        ("0,0\n1,0.2\n2,-1.5\n", r"road.csv line 3: the road falls 1.7 m over 1 m from line 2 "
                                 r"\(170 % grade\), beyond the plausibility limits \(35 % over "
                                 r"1 m, a step of 0.3 m; is the file in mm\?\)"),
    ])
    def test_bad_csv(self, tmp_path, text, match):
        p = write(tmp_path, text)
        with pytest.raises(RoadError, match=match):
            MeasuredRoad.from_csv(p)

    def test_file_problems(self, tmp_path):
        with pytest.raises(RoadError, match=r"road CSV '.*nope.csv' not found"):
            MeasuredRoad.from_csv(tmp_path / "nope.csv")
        with pytest.raises(RoadError, match=r"is a directory, not a file"):
            MeasuredRoad.from_csv(tmp_path)
        p = tmp_path / "bin.csv"
        p.write_bytes(b"\xff\xfe\x00\x81garbage")
        with pytest.raises(RoadError, match=r"bin.csv' is not a UTF-8 text file"):
            MeasuredRoad.from_csv(p)

    def test_options_and_arrays(self, tmp_path):
        p = write(tmp_path, "0,0\n1,1.5\n")
        assert MeasuredRoad.from_csv(p, max_grade_pct=200.0).elevation_m(0.5) == 0.75
        with pytest.raises(RoadError, match=r"past_end must be one of raise, hold, got 'wrap'"):
            MeasuredRoad.from_csv(p, past_end="wrap")
        with pytest.raises(RoadError, match=r"max_grade_pct must be a finite number > 0"):
            MeasuredRoad.from_csv(p, max_grade_pct=0)
        with pytest.raises(RoadError, match=r"max_step_m must be a finite number > 0"):
            MeasuredRoad.from_csv(p, max_step_m=float("nan"))
        with pytest.raises(RoadError, match=r"<arrays>: distances and elevations must be 1-D "
                                            r"of equal length, got shapes \(3,\) and \(2,\)"):
            MeasuredRoad([0, 1, 2], [0, 0])
        with pytest.raises(RoadError, match=r"<arrays> row 1: distance 0.0 m is not greater"):
            MeasuredRoad([0.0, 0.0], [0, 0])


class TestPlausibilityBySlope:
    """A measured route keeps its elevation: the check is on the grade and on single jumps,
    not on the level."""

    def test_a_route_over_a_hill_loads(self, tmp_path):
        # a 6 % grade held for 100 m and a 12 m hill: tens of metres of elevation
        x = np.arange(0.0, 2000.0, 0.5)
        z = np.clip(x - 100.0, 0.0, 100.0) * 0.06 + 12.0 * 0.5 * (
            1 - np.cos(2 * np.pi * np.clip(x - 1000.0, 0.0, 600.0) / 600.0))
        p = tmp_path / "route.csv"
        np.savetxt(p, np.c_[x, z], delimiter=",")
        road = MeasuredRoad.from_csv(p)
        assert road.elevation_m(150.0) == pytest.approx(3.0)
        assert road.elevation_m(1300.0) == pytest.approx(6.0 + 12.0)

    def test_a_kerb_is_a_step_not_a_unit_error(self):
        # 0.25 m in one 1 cm row: a step; over the 1 m baseline it is a 25 % grade
        x = np.arange(0.0, 10.0, 0.01)
        z = np.where(x >= 5.0, 0.25, 0.0)
        assert MeasuredRoad(x, z).elevation_m(6.0) == 0.25
        with pytest.raises(RoadError, match=r"row 500: the road rises 0.4 m over 0.01 m"):
            MeasuredRoad(x, np.where(x >= 5.0, 0.4, 0.0))

    def test_a_file_in_mm_is_refused_by_its_slope(self):
        # the same class B road in m loads; in mm every slope is 1000 times too steep
        x = np.arange(0.0, 250.0, 0.1)
        z = road_time_series_of(x)
        MeasuredRoad(x, z)
        with pytest.raises(RoadError, match=r"is the file in mm\?"):
            MeasuredRoad(x, 1000.0 * z)


def road_time_series_of(x_m: np.ndarray) -> np.ndarray:
    """The elevation of the synthetic class B road (seed 0) at distances ``x_m`` [m]."""
    return rp.SyntheticRoad(rp.RoadSpec(road_class="B", seed=0)).elevation_m(x_m)


def test_public_api_and_no_ros():
    import pathlib

    assert set(rp.__all__) >= {"Road", "RoadError", "RoadClass", "RoadSpec", "SyntheticRoad",
                               "MeasuredRoad", "road_class", "road_time_series",
                               "n_samples_for", "speed_ms", "psd_m3"}
    for name in rp.__all__:
        assert hasattr(rp, name), name
    pkg = pathlib.Path(rp.__file__).parent
    for f in ("__init__.py", "iso8608.py", "synthesis.py", "timebase.py", "csv_road.py",
              "events.py", "terrain.py", "checks.py"):
        assert "rclpy" not in (pkg / f).read_text()

"""ISO 2631-1 metrics recomputed from the raw recorded accelerometer, beside the live ones.

The recorded ``linear_acceleration.z`` is specific force (REP 145: +9.80665 m/s^2 at rest), so
``gravity_m_s2`` is subtracted first, as the live comfort monitor does; the Wk filter then
starts from zero state at the first sample, with no settling interval, as in the monitor, so the
two evaluate the same record the same way and must agree (``rel_diff``). The samples are taken
as recorded, in log-time order; non-finite ones and stamps that do not increase are dropped and
counted, as the monitor drops them. Missing samples (gaps in the stamps) are *not* filled: the
recorded samples are treated as contiguous at ``fs_hz``, which is what the monitor did live;
where there are gaps, ``aw_rms_gapfilled`` gives the value on the full time grid (linear
interpolation across the gaps) for comparison.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from seat_control.comfort.metrics import ComfortMetrics, evaluate, running_rms, window_samples
from seat_control.comfort.weighting import design_wk
from seat_sim.params import GRAVITY_M_S2

from seat_common.errors import BagError
from .extract import RunData
from .timing import sample_period_ns

__all__ = ["ComfortResult", "comfort_result", "infer_fs_hz", "MONITOR_KEYS",
           "AGREEMENT_TOLERANCE"]

#: Live metrics compared with the recomputed ones (topic role = ComfortMetrics field).
MONITOR_KEYS = ("aw_rms", "mtvv", "vdv", "crest_factor")
#: Largest relative difference between recomputed and live metrics that counts as agreement.
AGREEMENT_TOLERANCE = 0.01


@dataclass
class ComfortResult:
    """Recomputed metrics, live metrics and the arrays the figures need.

    Attributes
    ----------
    metrics : ComfortMetrics
        Recomputed from the raw accelerometer, gravity removed.
    gravity_m_s2 : float
        Subtracted from every sample [m/s^2].
    fs_hz : float
        Sample rate used [Hz]; ``fs_source`` says where it came from.
    accel_mean_m_s2 : float
        Mean of the raw recorded signal [m/s^2] (about g for a REP 145 accelerometer).
    dropped_nonfinite, dropped_backwards : int
        Samples left out (NaN/Inf; stamp not after the previous one).
    monitor : dict of str to float or None
        Last value of each live metric topic (``aw_rms``, ``mtvv``, ``vdv``,
        ``crest_factor``, ``running_rms``).
    monitor_samples : int or None
        Samples the live monitor had evaluated (its last /diagnostics).
    rel_diff : dict of str to float or None
        ``recomputed / live - 1`` per metric of :data:`MONITOR_KEYS`.
    aw_rms_gapfilled : float or None
        a_w RMS on the full stamp grid, gaps linearly interpolated [m/s^2] (None: no gaps).
    t_s, a_m_s2, aw_m_s2 : (n,) ndarray
        Time from the first stamp [s], acceleration without gravity and weighted [m/s^2].
    running_t_s, running_m_s2 : ndarray
        1 s running RMS and the time of each value (end of its window) [s, m/s^2].
    a_grid_m_s2 : (N,) ndarray
        The acceleration on the full stamp grid, gaps linearly interpolated (``a_m_s2`` when
        there are no gaps): what spectra are computed from, so that a record with gaps does
        not have its frequencies shifted up.
    notes : list of str
    """

    metrics: ComfortMetrics
    gravity_m_s2: float
    fs_hz: float
    fs_source: str
    accel_mean_m_s2: float
    dropped_nonfinite: int
    dropped_backwards: int
    monitor: dict
    monitor_samples: int | None
    rel_diff: dict
    aw_rms_gapfilled: float | None
    t_s: np.ndarray
    a_m_s2: np.ndarray
    aw_m_s2: np.ndarray
    running_t_s: np.ndarray
    running_m_s2: np.ndarray
    a_grid_m_s2: np.ndarray
    notes: list = field(default_factory=list)

    @property
    def agrees(self) -> bool | None:
        """Whether every compared live metric is within :data:`AGREEMENT_TOLERANCE`."""
        vals = [v for v in self.rel_diff.values() if v is not None]
        if not vals:
            return None
        return all(abs(v) <= AGREEMENT_TOLERANCE for v in vals)

    def summary(self) -> dict:
        """JSON-ready numbers (NaN -> None)."""
        m = self.metrics.as_dict()
        out = {
            "aw_rms": m["aw_rms"], "mtvv": m["mtvv"], "vdv": m["vdv"],
            "crest_factor": m["crest_factor"], "peak_m_s2": m["peak"],
            "comfort": m["comfort"], "a8": m["a8"], "a8_status": m["a8_status"],
            "vdv_exposure": m["vdv_exposure"], "vdv_status": m["vdv_status"],
            "crest_factor_exceeded": m["crest_factor_exceeded"],
            "mtvv_ratio": m["mtvv_ratio"], "vdv_ratio": m["vdv_ratio"],
            "duration_s": m["duration_s"], "n_samples": m["n_samples"],
            "fs_hz": self.fs_hz, "fs_source": self.fs_source,
            "exposure_h": m["exposure_h"], "settle_s": m["settle_s"],
            "wk_accurate_to_hz": m["wk_accurate_to_hz"],
            "gravity_removed_m_s2": self.gravity_m_s2,
            "accel_mean_raw_m_s2": _clean(self.accel_mean_m_s2),
            "dropped_nonfinite": self.dropped_nonfinite,
            "dropped_backwards": self.dropped_backwards,
            "aw_rms_gapfilled": _clean(self.aw_rms_gapfilled),
            "aw_rms_monitor": _clean(self.monitor.get("aw_rms")),
            "mtvv_monitor": _clean(self.monitor.get("mtvv")),
            "vdv_monitor": _clean(self.monitor.get("vdv")),
            "crest_factor_monitor": _clean(self.monitor.get("crest_factor")),
            "running_rms_last_monitor": _clean(self.monitor.get("running_rms")),
            "monitor_samples": self.monitor_samples,
            "rel_diff": {k: _clean(v) for k, v in self.rel_diff.items()},
            "agrees_within": AGREEMENT_TOLERANCE,
            "agrees": self.agrees,
            "iso_notes": list(m["notes"]),
        }
        return out


def _clean(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def infer_fs_hz(stamp_ns: np.ndarray) -> float:
    """Sample rate from the sampling step of the stamps [Hz], rounded to 1 mHz.

    The step is :func:`.timing.sample_period_ns` (robust to gaps: a record missing every
    other sample still gives the true rate, not half of it).

    Raises
    ------
    BagError
        If the stamps never increase.
    """
    dt_ns = sample_period_ns(stamp_ns)
    if not dt_ns:
        raise BagError("the accelerometer stamps do not increase; cannot tell the sample "
                       "rate (pass --fs HZ)")
    return round(1e9 / dt_ns, 3)


def _monitor_values(d: RunData) -> dict:
    out = {}
    for key in MONITOR_KEYS + ("running_rms",):
        series = d.metrics.get(key)
        out[key] = float(series[1][-1]) if series is not None and len(series[1]) else None
    return out


def _monitor_samples(d: RunData) -> int | None:
    st = d.last_diagnostic("comfort")
    if st is None:
        return None
    try:
        return int(float(st["values"].get("samples", "")))
    except ValueError:
        return None


def comfort_result(d: RunData, *, gravity_m_s2: float = GRAVITY_M_S2,
                   fs_hz: float | None = None, exposure_h: float = 8.0) -> ComfortResult:
    """Recompute the ISO 2631-1 metrics of a run from its raw accelerometer samples.

    Parameters
    ----------
    d : RunData
    gravity_m_s2 : float
        Subtracted from ``linear_acceleration.z`` [m/s^2]; 0 for a gravity-compensated sensor.
    fs_hz : float, optional
        Sample rate [Hz]; by default from the median stamp step.
    exposure_h : float
        Daily exposure for A(8) and the daily VDV [h].

    Raises
    ------
    BagError
        No accelerometer samples, or less than one second of them.
    """
    imu = d.roles.get("imu", "the accelerometer topic")
    notes: list[str] = []
    a_raw = np.asarray(d.accel, dtype=float)
    stamps = np.asarray(d.imu_stamp_ns, dtype=np.int64)
    if a_raw.size == 0:
        raise BagError(f"bag {str(d.path)!r}: {imu} holds no messages; nothing to analyse")
    finite = np.isfinite(a_raw)
    keep = finite.copy()
    # drop stamps that do not increase (duplicates, reordering), as the live monitor does
    last = np.maximum.accumulate(np.where(finite, stamps, np.iinfo(np.int64).min))
    prev = np.concatenate([[np.iinfo(np.int64).min], last[:-1]])
    backwards = finite & (stamps <= prev)
    keep &= ~backwards
    n_nan, n_back = int((~finite).sum()), int(backwards.sum())
    if n_nan:
        notes.append(f"{n_nan} non-finite accelerometer samples were left out")
    if n_back:
        notes.append(f"{n_back} accelerometer samples whose stamp did not increase were left "
                     "out")
    a_raw, stamps = a_raw[keep], stamps[keep]
    if fs_hz is None:
        if stamps.size < 2:
            raise BagError(f"bag {str(d.path)!r}: only {stamps.size} usable accelerometer "
                           f"sample on {imu}; ISO 2631-1 metrics need at least 1 s")
        fs, source = infer_fs_hz(stamps), "sampling step of the accelerometer stamps"
    else:
        fs, source = float(fs_hz), "given (--fs)"
    design_wk(fs)                          # a clear error for a rate the weighting refuses
    w = window_samples(fs)
    if a_raw.size < w:
        raise BagError(f"bag {str(d.path)!r}: only {a_raw.size} accelerometer samples "
                       f"({a_raw.size / fs:.3g} s at {fs:g} Hz) on {imu}; ISO 2631-1 metrics "
                       "need at least 1 s (one running-RMS window)")
    mean = float(np.mean(a_raw))
    if gravity_m_s2 and abs(mean - gravity_m_s2) > 2.0 and abs(mean) < 2.0:
        notes.append(f"the raw accelerometer mean is {mean:.3f} m/s^2, not about g: the sensor "
                     "looks gravity-compensated; rerun with --gravity 0")
    elif not gravity_m_s2 and abs(mean - GRAVITY_M_S2) < 2.0:
        notes.append(f"the raw accelerometer mean is {mean:.3f} m/s^2 (about g) but no gravity "
                     "was subtracted (--gravity 0): the 0.4 Hz high-pass transient inflates "
                     "every metric")
    a = a_raw - gravity_m_s2
    m = evaluate(a, fs, exposure_h=exposure_h)
    sos = design_wk(fs).sos
    from scipy.signal import sosfilt
    aw = sosfilt(sos, a)
    t = (stamps - stamps[0]) * 1e-9
    rr = running_rms(aw, fs)
    rr_t = t[w - 1:]
    gapfilled = None
    a_grid = a
    k = np.rint((stamps - stamps[0]) * fs * 1e-9).astype(np.int64)
    if k.size and k[-1] + 1 > k.size:
        from seat_control.comfort import fill_gaps
        a_grid, n_filled = fill_gaps(k, a)
        gapfilled = evaluate(a_grid, fs, exposure_h=exposure_h).aw_rms
        notes.append(f"{k[-1] + 1 - k.size} accelerometer samples are missing (gaps in the "
                     f"stamps; {n_filled} of them in gaps of up to 1 s, interpolated); the "
                     f"metrics use the {k.size} recorded samples as contiguous; with the gaps "
                     f"interpolated, as the live monitor does, a_w RMS is "
                     f"{gapfilled:.4f} m/s^2")
    live = _monitor_values(d)
    rel = {}
    for key in MONITOR_KEYS:
        lv = live.get(key)
        mine = getattr(m, key)
        rel[key] = (mine / lv - 1.0) if lv not in (None, 0.0) and math.isfinite(mine) else None
    if all(v is None for v in live.values()):
        notes.append("no live comfort metrics in the bag (no /comfort/* messages): nothing to "
                     "compare the recomputed ones with")
    mon_n = _monitor_samples(d)
    if mon_n is not None and mon_n != a.size:
        notes.append(f"the live monitor evaluated {mon_n} samples, the recorder {a.size}")
    return ComfortResult(m, float(gravity_m_s2), fs, source, mean, n_nan, n_back, live, mon_n,
                         rel, gapfilled, t, a, aw, rr_t, rr, a_grid, notes)

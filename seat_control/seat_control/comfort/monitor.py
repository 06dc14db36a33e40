"""The comfort monitor's work, without ROS: IMU batches in, metrics and a status out.

The ``comfort_monitor`` node (``seat_control.nodes.comfort_monitor_node``) takes the seat
accelerometer's messages as raw CDR bytes in batches and hands each batch to
:meth:`MonitorCore.push_raw`:

1. :class:`ImuBatchDecoder` reads ``header.stamp`` [ns], ``linear_acceleration.z`` [m/s^2]
   and ``header.frame_id`` of the whole batch with numpy at the byte offsets of its layout
   (:mod:`seat_common.cdr`, the analysis' decoder);
2. :func:`check_imu_batch` drops bad samples (undecodable, NaN/Inf, wrong frame, stamps
   backwards or in the future) and counts them, as array operations;
3. the accepted samples minus gravity are placed on the sample grid (stamp / period,
   rounded); samples the plant skipped are interpolated (:class:`.grid.GapFiller`), and the
   record is weighted by Wk in one :meth:`.stream.StreamingComfort.push_block`.

:meth:`MonitorCore.metric_values` and :meth:`MonitorCore.status` give what the node
publishes; :class:`TickSchedule` says on which tick of its one timer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seat_common import cdr

from .grid import GapFiller
from .stream import StreamingComfort

__all__ = ["ImuBatchDecoder", "check_imu_batch", "MonitorCore", "MonitorStatus",
           "TickSchedule", "METRIC_NAMES", "FINAL_METRIC_NAMES", "fresh_bag_dir"]

#: The metrics published at ``publish_rate_hz`` (each on /comfort/<name>).
METRIC_NAMES = ("running_rms", "aw_rms", "mtvv", "vdv", "crest_factor")
#: The metrics written once more at exit (the running RMS is not a final value).
FINAL_METRIC_NAMES = ("aw_rms", "mtvv", "vdv", "crest_factor")
_IMU_TYPE = "sensor_msgs/msg/Imu"
#: Distinct byte layouts (frame ids) remembered between batches.
_MAX_LAYOUTS = 8


class ImuBatchDecoder:
    """``header.stamp`` [ns], ``linear_acceleration.z`` and the frame of raw CDR Imu messages.

    Uses the layouts of :mod:`seat_common.cdr`: a message is walked once per byte
    layout (its frame id decides it), and every message of a batch with that layout has its
    fields read at the same offsets, vectorised. The layouts are remembered across batches,
    so a steady stream costs a few numpy calls per batch.
    """

    def __init__(self) -> None:
        self._layouts: list = []              # (layout, its key words), newest first

    def decode(self, datas: list[bytes]):
        """Decode a batch.

        Returns
        -------
        stamp_ns : (n,) int64 ndarray
        az_m_s2 : (n,) float64 ndarray
            NaN for an undecodable message.
        frame : (n,) object ndarray of str or None
            ``header.frame_id``; None for an undecodable message (too short, not plain CDR).
        """
        n = len(datas)
        sizes = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        starts = np.zeros(n, dtype=np.int64)
        np.cumsum(sizes[:-1], out=starts[1:])
        buf = np.frombuffer(b"".join(datas), dtype=np.uint8)
        if self._layouts and n:                   # the usual batch: one known layout
            lay, words = self._layouts[0]
            if sizes.min() == sizes.max() == lay.size and all(
                    (cdr.read_at(buf, starts + off, dt) == value).all()
                    for off, dt, value in words):
                stamp, az = self._fields(buf, starts, lay)
                frame = np.empty(n, dtype=object)
                frame.fill(lay.frame_id)
                return stamp, az, frame
        stamp = np.zeros(n, dtype=np.int64)
        az = np.full(n, np.nan)
        frame = np.full(n, None, dtype=object)
        remaining = np.arange(n)
        tried = 0
        while remaining.size:
            walked = -1
            if tried < len(self._layouts):        # a known layout first
                lay, words = self._layouts[tried]
                tried += 1
            else:                                 # a new one: walk the first message left
                walked = int(remaining[0])
                try:
                    lay = cdr.walk(_IMU_TYPE, datas[walked])
                except cdr.CdrError:
                    remaining = remaining[1:]
                    continue
                words = lay.key_words()
                self._layouts.insert(0, (lay, words))
                del self._layouts[_MAX_LAYOUTS:]
                tried = len(self._layouts)
            cand = remaining[sizes[remaining] == lay.size]
            for off, dt, value in words:
                if cand.size == 0:
                    break
                cand = cand[cdr.read_at(buf, starts[cand] + off, dt) == value]
            if walked >= 0 and (cand.size == 0 or cand[0] != walked):
                remaining = remaining[1:]         # cannot happen for a sane walk: no loop
            if cand.size == 0:
                continue
            stamp[cand], az[cand] = self._fields(buf, starts[cand], lay)
            frame[cand] = lay.frame_id
            remaining = remaining[~np.isin(remaining, cand, assume_unique=True)]
        return stamp, az, frame

    @staticmethod
    def _fields(buf: np.ndarray, st: np.ndarray, lay):
        read_at, f = cdr.read_at, lay.fields
        sec = read_at(buf, st + f["stamp_sec"][0], f["stamp_sec"][1]).astype(np.int64)
        nsec = read_at(buf, st + f["stamp_nanosec"][0], f["stamp_nanosec"][1])
        return (sec * 1_000_000_000 + nsec.astype(np.int64),
                read_at(buf, st + f["az"][0], f["az"][1]).astype(np.float64))


def check_imu_batch(stamp_ns: np.ndarray, a_m_s2: np.ndarray, frame: np.ndarray, *,
                    frame_id: str, last_stamp_ns: int, future_limit_ns: float, dt_ns: int):
    """The monitor's input checks on a batch of samples in arrival order, vectorised.

    The result equals checking one sample after the other, in this order: undecodable
    (``frame`` None), non-finite acceleration, wrong frame (unless ``frame_id`` is ''), stamp
    not after the newest accepted one (backwards), stamp beyond ``future_limit_ns``; an
    accepted sample more than 1.5 ``dt_ns`` after the previous accepted one counts a gap.

    Parameters
    ----------
    stamp_ns : (n,) int64 ndarray
        ``header.stamp`` [ns].
    a_m_s2 : (n,) float ndarray
        ``linear_acceleration.z`` [m/s^2].
    frame : (n,) object ndarray
        ``header.frame_id`` (None: undecodable).
    frame_id : str
    last_stamp_ns : int
        Newest accepted stamp before the batch [ns]; -1 if none yet.
    future_limit_ns : float
        Latest acceptable stamp [ns] (now + max_future_s).
    dt_ns : int
        Sample period [ns].

    Returns
    -------
    keep : (m,) int ndarray
        Indices of the accepted samples, in order.
    counts : dict of str to int
        ``dropped_malformed``, ``dropped_nonfinite``, ``dropped_frame``,
        ``dropped_backwards``, ``dropped_future``, ``gaps``.
    last_stamp_ns : int
        Newest accepted stamp after the batch.
    """
    counts = dict(dropped_malformed=0, dropped_nonfinite=0, dropped_frame=0,
                  dropped_backwards=0, dropped_future=0, gaps=0)
    malformed = np.equal(frame, None)
    finite = np.isfinite(a_m_s2) & ~malformed
    counts["dropped_malformed"] = int(malformed.sum())
    counts["dropped_nonfinite"] = int((~finite & ~malformed).sum())
    ok = finite
    if frame_id:
        right = frame == frame_id
        counts["dropped_frame"] = int((ok & ~right).sum())
        ok = ok & right
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return idx, counts, last_stamp_ns
    t = stamp_ns[idx]
    future = t > future_limit_ns
    # backwards: not after the newest accepted stamp before it. Accepted stamps increase, so
    # that is the running max of the earlier not-future stamps (a backwards one never
    # raises it); the backwards check comes first, as sample by sample.
    run = np.maximum.accumulate(np.where(future, np.int64(-1), t))
    newest_before = np.empty_like(t)
    newest_before[0] = last_stamp_ns
    np.maximum(run[:-1], last_stamp_ns, out=newest_before[1:])
    backwards = t <= newest_before
    future &= ~backwards
    counts["dropped_backwards"] = int(backwards.sum())
    counts["dropped_future"] = int(future.sum())
    keep = ~(backwards | future)
    idx = idx[keep]
    if idx.size == 0:
        return idx, counts, last_stamp_ns
    t = t[keep]
    step = np.diff(t, prepend=np.int64(last_stamp_ns))
    gap = step > 1.5 * dt_ns
    if last_stamp_ns < 0:
        gap[0] = False
    counts["gaps"] = int(gap.sum())
    return idx, counts, int(t[-1])


@dataclass(frozen=True)
class MonitorStatus:
    """What the monitor reports on /diagnostics.

    Attributes
    ----------
    level : {"OK", "WARN"}
        WARN while no sample has arrived, or once a bad sample was dropped.
    message : str
    values : dict of str to object
        The counters, and once samples arrived the metrics, labels and exposure figures.
    """

    level: str
    message: str
    values: dict


class MonitorCore:
    """Input checks, gap filling and streaming ISO 2631-1 metrics of the seat accelerometer.

    Parameters
    ----------
    fs_hz : float
        Sample rate of the accelerometer [Hz].
    exposure_h : float
        Daily exposure for A(8) and the daily VDV [h].
    gravity_m_s2 : float
        Subtracted from every accepted sample [m/s^2] (the IMU reports specific force,
        REP 145); 0 to weight the samples as they come.
    frame_id : str
        Expected ``header.frame_id``; '' accepts any.
    max_future_s : float
        Samples stamped more than this after ``now_ns`` are dropped [s].
    waiting_for : str
        Named in the status while no sample has arrived (the topic).

    Raises
    ------
    ValueError
        A bad ``fs_hz`` or ``exposure_h`` (from :class:`.stream.StreamingComfort`).
    """

    def __init__(self, fs_hz: float, *, exposure_h: float = 8.0, gravity_m_s2: float = 0.0,
                 frame_id: str = "", max_future_s: float = 1.0,
                 waiting_for: str = "the accelerometer") -> None:
        self.sc = StreamingComfort(fs_hz, exposure_h=exposure_h)
        self.gravity_m_s2 = float(gravity_m_s2)
        self.dt_ns = int(round(1e9 / fs_hz))
        self.frame_id = frame_id
        self.max_future_ns = max_future_s * 1e9
        self.waiting_for = waiting_for
        self.gaps = GapFiller()          # samples the plant skipped, interpolated
        self.decoder = ImuBatchDecoder()
        self.last_stamp_ns = -1
        #: samples accepted, drops by reason, gaps and samples filled in, since the start
        self.counters = dict(samples=0, dropped_nonfinite=0, dropped_frame=0,
                             dropped_backwards=0, dropped_future=0, dropped_malformed=0,
                             gaps=0, samples_filled=0)

    @property
    def has_samples(self) -> bool:
        """Whether a sample was accepted."""
        return self.counters["samples"] > 0

    def push_raw(self, datas: list[bytes], now_ns: int) -> np.ndarray:
        """Decode, check and weight a batch of raw CDR ``sensor_msgs/msg/Imu`` messages in
        arrival order; ``now_ns`` is the present time [ns] on the stamps' clock. Returns
        the weighted samples [m/s^2] (those filled in included), shape (m,)."""
        t, a, frame = self.decoder.decode(datas)
        return self.push(t, a, frame, now_ns)

    def push(self, stamp_ns: np.ndarray, a_m_s2: np.ndarray, frame: np.ndarray,
             now_ns: int) -> np.ndarray:
        """:meth:`push_raw` on decoded samples: stamps [ns], ``linear_acceleration.z``
        [m/s^2] and frames (None: undecodable), each shape (n,)."""
        keep, counts, self.last_stamp_ns = check_imu_batch(
            stamp_ns, a_m_s2, frame, frame_id=self.frame_id,
            last_stamp_ns=self.last_stamp_ns, future_limit_ns=now_ns + self.max_future_ns,
            dt_ns=self.dt_ns)
        c = self.counters
        for k, v in counts.items():
            c[k] += v
        if keep.size == 0:
            return np.zeros(0)
        # samples the plant skipped (an overrun's bounded catch-up) are interpolated, so the
        # Wk filter runs on a uniform time base (seat_control.comfort.grid)
        sample = (stamp_ns[keep] + self.dt_ns // 2) // self.dt_ns
        aw = self.sc.push_block(self.gaps.push(sample, a_m_s2[keep] - self.gravity_m_s2))
        c["samples"] += int(keep.size)
        c["samples_filled"] = self.gaps.filled     # aw covers the samples and these
        return aw

    def metric_values(self, names: tuple[str, ...] = METRIC_NAMES) -> dict[str, float]:
        """The metrics [m/s^2; VDV m/s^1.75; crest factor 1] that are defined so far (a
        NaN one, such as the MTVV in the first second, is left out); empty before the
        first sample."""
        if not self.has_samples:
            return {}
        m = self.sc.metrics()
        values = {"running_rms": self.sc.running_rms, "aw_rms": m.aw_rms, "mtvv": m.mtvv,
                  "vdv": m.vdv, "crest_factor": m.crest_factor}
        return {k: float(values[k]) for k in names
                if values[k] is not None and not math.isnan(values[k])}

    def status(self) -> MonitorStatus:
        """The diagnostics status: the counters, the metrics, the Table 4 labels, A(8)."""
        c = self.counters
        values = dict(c)
        if not self.has_samples:
            return MonitorStatus("WARN", "waiting for " + self.waiting_for, values)
        m = self.sc.metrics()
        values.update(aw_rms=m.aw_rms, mtvv=m.mtvv, vdv=m.vdv, crest_factor=m.crest_factor,
                      duration_s=m.duration_s, comfort=", ".join(m.comfort), a8=m.a8,
                      a8_status=m.a8_status, vdv_exposure=m.vdv_exposure,
                      vdv_status=m.vdv_status)
        dropped = sum(v for k, v in c.items() if k.startswith("dropped"))
        text = f"a_w = {m.aw_rms:.3f} m/s^2: {', '.join(m.comfort)}" + (
            f"; {dropped} bad samples dropped" if dropped else "")
        return MonitorStatus("WARN" if dropped else "OK", text, values)


class TickSchedule:
    """Which tick of the monitor's one timer drains the input, publishes the metrics and
    the diagnostics (each timer is an executor wake-up, whose Python overhead, 0.5-1 ms
    here, is a large part of the node's CPU, so one timer does all three).

    Parameters
    ----------
    publish_rate_hz : float
        Rate of the metrics [Hz].
    drain_s : float
        Longest time between two drains of the input [s].
    diag_period_s : float
        Period of the diagnostics [s].
    """

    def __init__(self, publish_rate_hz: float, *, drain_s: float = 0.1,
                 diag_period_s: float = 1.0) -> None:
        #: the timer's period [s]: every tick drains the input
        self.period_s = min(drain_s, 1.0 / publish_rate_hz)
        self.metrics_every = max(1, int(round(1.0 / publish_rate_hz / self.period_s)))
        self.diag_every = max(1, int(round(diag_period_s / self.period_s)))
        self.ticks = 0

    def tick(self) -> tuple[bool, bool]:
        """Count a tick; returns (metrics due, diagnostics due)."""
        self.ticks += 1
        return self.ticks % self.metrics_every == 0, self.ticks % self.diag_every == 0


def fresh_bag_dir(bag_dir: str | Path) -> Path:
    """``bag_dir`` if it is free (absent, or an empty directory), else the first free
    ``<bag_dir>_1``, ``<bag_dir>_2``, ...: a restarted monitor never writes over its
    earlier bag."""
    base, i = Path(bag_dir), 0
    while base.exists() and (not base.is_dir() or any(base.iterdir())):
        i += 1
        base = Path(f"{bag_dir}_{i}")
    return base

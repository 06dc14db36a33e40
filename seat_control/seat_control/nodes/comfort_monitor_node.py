"""``comfort_monitor`` node: ISO 2631-1 on the seat accelerometer, streaming.

Subscribes /seat/imu (every sample, reliable). Subtracts gravity (the IMU reports specific
force, REP 145), weights each sample with Wk (seat_control.comfort.StreamingComfort) and
publishes, as std_msgs/Float64 for plotting: /comfort/aw (each weighted sample), and at
``publish_rate_hz``: /comfort/running_rms (tau = 1 s), /comfort/aw_rms (cumulative),
/comfort/mtvv, /comfort/vdv, /comfort/crest_factor; plus the comfort labels, A(8) and the
input checks on /diagnostics. With ``bag_dir`` set it also logs what it publishes to its own
rosbag2 MCAP, each topic with the QoS its publisher offers (``offered_qos_profiles``, as
the graph recorder stores them; ``ros2 bag play`` replays a topic with them). Bad samples
(NaN/Inf, wrong frame, stamps backwards or in the future, undecodable bytes) are dropped and
counted, never weighted.

CPU (the node shares a 2-core machine with the 1 kHz loop): one timer (``_DRAIN_S``, at
most 100 ms) takes every pending IMU sample as raw CDR bytes (no Python message objects),
decodes the stamps and ``linear_acceleration.z`` of the whole batch with numpy at the byte
offsets of its layout (:mod:`seat_common.cdr`, the analysis' decoder), runs the input
checks on the batch as array operations (:func:`check_imu_batch`), and weights it in one
:meth:`~seat_control.comfort.StreamingComfort.push_block`; the same tick publishes the
metrics when due (``publish_rate_hz``) and the diagnostics once a second.
"""
from __future__ import annotations

import math
import time

import numpy as np
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from seat_control.comfort import GapFiller, StreamingComfort
from seat_common.interfaces import FRAME_SEAT, RECORDED_PUB, RECORDED_SUB, RECORDED_TOPICS, TOPICS
from seat_common.node import (OK, WARN, Diagnostics, StartupError, apply_rt_params,
                                   declare_params, qos_profile, run_node)
from seat_common.polling import PolledSubscription
from seat_sim.params import GRAVITY_M_S2
from seat_common.paramspec import RT_PARAMS, ParamSpec

__all__ = ["ComfortMonitorNode", "MONITOR_PARAMS", "ImuBatchDecoder", "check_imu_batch", "main"]

MONITOR_PARAMS = (
    ParamSpec("fs_hz", 1000.0, "sample rate of the accelerometer topic", "Hz", lo=50.0,
              hi=100000.0),
    ParamSpec("remove_gravity", True, "subtract g from linear_acceleration.z (REP 145 IMU)"),
    ParamSpec("gravity_m_s2", GRAVITY_M_S2, "gravity subtracted", "m/s^2", lo=0.0, hi=20.0),
    ParamSpec("frame_id", FRAME_SEAT, "expected frame of the IMU ('' = accept any)"),
    ParamSpec("publish_rate_hz", 10.0, "rate of the metric topics", "Hz", lo=0.1, hi=1000.0),
    ParamSpec("publish_weighted", False,
              "publish every weighted sample on /comfort/aw (1 kHz; off by default to spare "
              "CPU: the analysis recomputes it from the raw accelerometer)"),
    ParamSpec("exposure_h", 8.0, "daily exposure for A(8) and the daily VDV", "h", lo=0.0,
              lo_open=True, hi=24.0),
    ParamSpec("max_future_s", 1.0, "drop samples stamped further than this in the future",
              "s", lo=0.0),
    ParamSpec("bag_dir", "", "directory of the monitor's own metrics bag ('' = none)"),
    ParamSpec("chunk_duration_s", 0.5, "bag chunk duration (crash-safety bound)", "s",
              lo=0.01, hi=10.0),
) + RT_PARAMS

_METRIC_TOPICS = ("running_rms", "aw_rms", "mtvv", "vdv", "crest_factor")
#: Longest time between two drains of the IMU queue [s] (100 samples at 1 kHz; the DDS
#: queue holds RECORDED_SUB.depth = 2000).
_DRAIN_S = 0.1
_DIAG_PERIOD_S = 1.0
#: Most samples one drain takes (more stay queued for the next tick).
_DRAIN_LIMIT = 5000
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
        from seat_common import cdr   # the analysis' CDR layouts (no rclpy)
        self._cdr = cdr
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
        cdr = self._cdr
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

    def _fields(self, buf: np.ndarray, st: np.ndarray, lay):
        read_at, f = self._cdr.read_at, lay.fields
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


class ComfortMonitorNode(Node):
    def __init__(self) -> None:
        super().__init__("comfort_monitor")
        cfg = declare_params(self, MONITOR_PARAMS)
        self.cfg = cfg
        apply_rt_params(self, cfg)
        try:
            self.sc = StreamingComfort(cfg["fs_hz"], exposure_h=cfg["exposure_h"])
        except ValueError as exc:
            raise StartupError(f"comfort_monitor: {exc}") from None
        self.g = cfg["gravity_m_s2"] if cfg["remove_gravity"] else 0.0
        self.dt_ns = int(round(1e9 / cfg["fs_hz"]))
        self.gaps = GapFiller()          # samples the plant skipped, interpolated
        q = qos_profile(RECORDED_PUB)
        self.pub_aw = self.create_publisher(Float64, TOPICS.aw, q)
        self.pubs = {name: self.create_publisher(Float64, getattr(TOPICS, name), q)
                     for name in _METRIC_TOPICS}
        self.diag = Diagnostics(self)
        self.bag = self._open_bag(cfg["bag_dir"]) if cfg["bag_dir"] else None
        # IMU samples are taken as raw CDR in batches from one timer (one executor wake-up
        # per ~100 samples); the DDS queue (depth 2000) holds them in between.
        self.imu_sub = PolledSubscription(self, Imu, TOPICS.imu, qos_profile(RECORDED_SUB),
                                          raw=True)
        self.decoder = ImuBatchDecoder()
        self.aw_msg = Float64()
        self.last_stamp_ns = -1
        self.counters = dict(samples=0, dropped_nonfinite=0, dropped_frame=0,
                             dropped_backwards=0, dropped_future=0, dropped_malformed=0,
                             gaps=0, samples_filled=0)
        # one timer for input, metrics and diagnostics: each timer is an executor wake-up,
        # whose Python overhead (0.5-1 ms here) is a large part of this node's CPU
        period_s = min(_DRAIN_S, 1.0 / cfg["publish_rate_hz"])
        self._metrics_every = max(1, int(round(1.0 / cfg["publish_rate_hz"] / period_s)))
        self._diag_every = max(1, int(round(_DIAG_PERIOD_S / period_s)))
        self._ticks = 0
        self.create_timer(period_s, self._tick)

    def _tick(self) -> None:
        self._drain_imu()
        self._ticks += 1
        if self._ticks % self._metrics_every == 0:
            self._publish_metrics()
        if self._ticks % self._diag_every == 0:
            self._publish_diagnostics()

    def _open_bag(self, bag_dir: str):
        from pathlib import Path

        from seat_common.bag.qos import QosProfile
        from seat_common.bag.writer import BagWriter  # the shared rosbag2 MCAP writer
        # A restarted monitor never overwrites its earlier bag: it opens <bag_dir>_1, _2, ...
        base, i = Path(bag_dir), 0
        while base.exists() and (not base.is_dir() or any(base.iterdir())):
            i += 1
            base = Path(f"{bag_dir}_{i}")
        if i:
            self.get_logger().warning(f"{bag_dir} holds an earlier bag; logging to {base}")
        bag_dir = str(base)
        try:
            w = BagWriter(bag_dir, chunk_duration_s=self.cfg["chunk_duration_s"])
            w.open()
        except ValueError as exc:
            raise StartupError(f"comfort_monitor: {exc}") from None
        ns = self.get_namespace().rstrip("/")
        self._bag_names = {}
        pubs = {"aw": self.pub_aw, **self.pubs, "diagnostics": self.diag.publisher}
        for name in ("aw",) + _METRIC_TOPICS + ("diagnostics",):
            rel = getattr(TOPICS, name)
            full = rel if rel.startswith("/") else f"{ns}/{rel}"
            w.add_topic(full, RECORDED_TOPICS[rel],
                        offered_qos=[QosProfile.from_qos(pubs[name].qos_profile)])
            self._bag_names[name] = full
        return w

    def _log(self, name: str, msg, now_ns: int) -> None:
        if self.bag is not None:
            self.bag.write(self._bag_names[name], serialize_message(msg), now_ns, now_ns)

    # ------------------------------------------------------------------ input
    def _drain_imu(self) -> None:
        take = self.imu_sub.take
        datas = []
        for _ in range(_DRAIN_LIMIT):
            r = take()
            if r is None:
                break
            datas.append(r[0])
        if datas:
            self._on_imu_batch(datas)

    def _on_imu_batch(self, datas: list[bytes]) -> None:
        t, a, frame = self.decoder.decode(datas)
        limit = self.get_clock().now().nanoseconds + self.cfg["max_future_s"] * 1e9
        keep, counts, self.last_stamp_ns = check_imu_batch(
            t, a, frame, frame_id=self.cfg["frame_id"], last_stamp_ns=self.last_stamp_ns,
            future_limit_ns=limit, dt_ns=self.dt_ns)
        c = self.counters
        for k, v in counts.items():
            c[k] += v
        if keep.size == 0:
            return
        # samples the plant skipped (an overrun's bounded catch-up) are interpolated, so the
        # Wk filter runs on a uniform time base (seat_control.comfort.grid)
        sample = (t[keep] + self.dt_ns // 2) // self.dt_ns
        aw = self.sc.push_block(self.gaps.push(sample, a[keep] - self.g))
        c["samples"] += int(keep.size)
        c["samples_filled"] = self.gaps.filled     # aw covers the samples and these
        if self.cfg["publish_weighted"]:
            msg = self.aw_msg
            for v in aw.tolist():
                msg.data = v
                self.pub_aw.publish(msg)
                if self.bag is not None:
                    self._log("aw", msg, time.time_ns())

    # ------------------------------------------------------------------ output
    def _publish_metrics(self) -> None:
        if self.counters["samples"] == 0:
            return
        m = self.sc.metrics()
        now = time.time_ns()
        values = {"running_rms": self.sc.running_rms, "aw_rms": m.aw_rms, "mtvv": m.mtvv,
                  "vdv": m.vdv, "crest_factor": m.crest_factor}
        for name, v in values.items():
            if v is None or (isinstance(v, float) and math.isnan(v)):
                continue
            msg = Float64(data=float(v))
            self.pubs[name].publish(msg)
            self._log(name, msg, now)
        if self.bag is not None:
            self.bag.flush_due()

    def _publish_diagnostics(self) -> None:
        c = self.counters
        values = dict(c)
        level, text = WARN, "waiting for " + TOPICS.imu
        if c["samples"]:
            m = self.sc.metrics()
            values.update(aw_rms=m.aw_rms, mtvv=m.mtvv, vdv=m.vdv, crest_factor=m.crest_factor,
                          duration_s=m.duration_s, comfort=", ".join(m.comfort), a8=m.a8,
                          a8_status=m.a8_status, vdv_exposure=m.vdv_exposure,
                          vdv_status=m.vdv_status)
            dropped = sum(v for k, v in c.items() if k.startswith("dropped"))
            level = WARN if dropped else OK
            text = f"a_w = {m.aw_rms:.3f} m/s^2: {', '.join(m.comfort)}" + (
                f"; {dropped} bad samples dropped" if dropped else "")
        arr = self.diag.publish(level, text, values, name="seatstack: comfort")
        self._log("diagnostics", arr, time.time_ns())

    def on_exit(self) -> None:
        try:
            self._drain_imu()
            if self.counters["samples"] and self.context.ok():
                self._publish_metrics()       # final values, also into the bag
                self._publish_diagnostics()
        except Exception:  # context already shut down by SIGINT: log the finals directly
            if self.bag is not None and self.counters["samples"]:
                m = self.sc.metrics()
                now = time.time_ns()
                for name in ("aw_rms", "mtvv", "vdv", "crest_factor"):
                    v = getattr(m, name)
                    if v == v:
                        self._log(name, Float64(data=float(v)), now)
        finally:
            if self.bag is not None:
                self.bag.close()
                self.bag = None


def main(args=None) -> int:
    return run_node(ComfortMonitorNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

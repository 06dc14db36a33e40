"""``road_profile`` node: publishes the road under the wheel, ahead of time.

The road (ISO 8608 class + seed, or a measured CSV; either with the discrete events of the
``road_events`` parameter on top, and a CSV also with its own ``# event:`` lines) is
converted to time at the bus speed and
published on /road/profile as trajectory_msgs/JointTrajectory chunks: one point per plant
sample, ``positions[0]`` = road elevation zeta [m], ``time_from_start`` = t_k = k dt since
the start of the drive (``header.stamp`` is zero: times are drive-relative). Chunks go out
``lead_s`` ahead of the drive with reliable, transient-local QoS, so the plant never waits
and a late subscriber still gets the start of the drive. The samples are exactly those of
the offline engine for the same road and seed (both call road_time_series).

Which clock the lead is on (:meth:`RoadNode.horizon`): in real time, the wall clock since
the node started. With ``use_sim_time`` (lockstep: the plant owns /clock and steps as fast
as its answers come), the simulated clock, so the road keeps ahead of a plant that runs
faster than real time and never waits for it. The drive's start on /clock is not known
here, so it is bounded from below by what was already published (the plant cannot be past
the last sample it was sent): the estimate of the plant's sample never falls short of the
true one, and the road runs between ``lead_s`` and about twice that ahead. The ticks are then
on the wall clock, so they go on while simulated time stands still; before the first /clock
the node has published ``lead_s`` of road, so the plant can start.

CPU (the node shares a 2-core machine with the 1 kHz loop): the samples are computed in
blocks of ``_BLOCK_S`` of drive with one vectorised road_time_series call, and each block's
chunks are encoded to CDR at once with numpy into a fixed template (every full chunk has the
same layout), then published as serialized bytes, so no Python message object is built per
chunk or per point. One timer (``_TICK_S``, 100 ms) publishes the chunks that came due since
the last tick (one 100 ms chunk by default; the plant reads chunks as raw CDR, so their size
costs it little) in a burst, and the diagnostics once a second. Each executor wake-up
costs 0.5-1 ms of CPU on the 2-core bench box, a publish 0.1-0.2 ms.
"""
from __future__ import annotations

import math
import struct
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from road_profile.csv_road import MeasuredRoad
from road_profile.events import parse_events
from road_profile.synthesis import RoadSpec, SyntheticRoad
from road_profile.timebase import n_samples_for, road_time_series
from seat_common.cdrtemplate import find_unique
from seat_common.interfaces import ROAD_QOS, TOPICS
from seat_common.node import (OK, Diagnostics, StartupError, apply_rt_params,
                                   declare_params, qos_profile, run_node)
from seat_common.paramspec import RT_PARAMS, ParamSpec

__all__ = ["RoadNode", "ROAD_PARAMS", "ChunkEncoder", "road_from_params", "main"]

#: Drive time computed (and encoded) at once [s]: 10 s = 10,000 samples at 1 kHz, ~20 ms.
_BLOCK_S = 10.0
#: Longest period of the publishing timer [s]; the chunks that came due go out in a burst.
_TICK_S = 0.1
_DIAG_PERIOD_NS = 1_000_000_000

_DEFAULT = RoadSpec()

ROAD_PARAMS = (
    ParamSpec("road_class", "B", "ISO 8608 class: paper's A-D or ISO-A..ISO-H"),
    ParamSpec("seed", 0, "seed of the random phases", "", lo=0),
    ParamSpec("speed_kmh", 100.0, "bus speed", "km/h", lo=0.0, lo_open=True, hi=300.0),
    ParamSpec("road_csv", "", "CSV of measured (distance m, elevation m); empty = synthetic"),
    ParamSpec("road_events", "", "discrete events on top of the road, specs joined with ';', "
              "e.g. 'hump:circular:h=0.075,l=3.7@100; step:h=0.03@300' (m; docs/road.md); "
              "empty = none"),
    ParamSpec("n_harmonics", _DEFAULT.n_harmonics, "harmonics of eq. (24)", "", lo=1,
              hi=100000),
    ParamSpec("n_min_cycles_m", _DEFAULT.n_min_cycles_m, "lowest spatial frequency",
              "cycles/m", lo=0.0, lo_open=True),
    ParamSpec("n_max_cycles_m", _DEFAULT.n_max_cycles_m, "highest spatial frequency",
              "cycles/m", lo=0.0, lo_open=True),
    ParamSpec("rate_hz", 1000.0, "sample rate of the road (= the plant's rate)", "Hz",
              lo=10.0, hi=10000.0),
    ParamSpec("duration_s", 0.0, "samples to publish, as drive time (0 = distance or forever)",
              "s", lo=0.0),
    ParamSpec("distance_m", 0.0, "samples to publish, as distance (0 = duration or forever)",
              "m", lo=0.0),
    ParamSpec("chunk_s", 0.1, "duration of one published chunk", "s", lo=0.001, hi=10.0),
    ParamSpec("lead_s", 1.0, "how far ahead of the drive the road is published (of the wall "
              "clock; with use_sim_time, of the simulated clock)", "s", lo=0.0, hi=30.0),
) + RT_PARAMS


class RoadNode(Node):
    def __init__(self) -> None:
        super().__init__("road_profile")
        cfg = declare_params(self, ROAD_PARAMS)
        self.cfg = cfg
        apply_rt_params(self, cfg)
        self.dt_s = 1.0 / cfg["rate_hz"]
        try:
            self.road = road_from_params(cfg)
            n_total = None
            if cfg["duration_s"] or cfg["distance_m"]:
                n_total = n_samples_for(distance_m=cfg["distance_m"] or None,
                                        duration_s=cfg["duration_s"] or None,
                                        speed_kmh=cfg["speed_kmh"], dt_s=self.dt_s)
            if math.isfinite(self.road.length_m):
                n_road = int(self.road.length_m / (cfg["speed_kmh"] / 3.6) / self.dt_s) + 1
                n_total = n_road if n_total is None else min(n_total, n_road)
        except ValueError as exc:
            raise StartupError(f"road_profile: {exc}") from None
        self.n_total = n_total
        self.chunk = max(1, int(round(cfg["chunk_s"] / self.dt_s)))
        self.dt_ns = int(round(self.dt_s * 1e9))
        self.encoder = ChunkEncoder(self.dt_ns)
        self.block_chunks = max(1, int(round(_BLOCK_S / (self.chunk * self.dt_s))))
        self._block: list[bytes] = []     # encoded chunks of the current block
        self._block_k0 = 0                # sample index of its first chunk
        self.pub = self.create_publisher(JointTrajectory, TOPICS.road, qos_profile(ROAD_QOS))
        self.diag = Diagnostics(self)
        self.next_k = 0
        self.t_start = time.monotonic()
        self._next_diag_ns = 0
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self._t0_sim_ns: int | None = None   # lower bound of the drive's start on /clock [ns]
        # one timer for the chunks and the diagnostics (each timer is a wake-up of the
        # executor, whose Python overhead is most of this node's CPU); on simulated time it
        # ticks on the wall clock, so that it goes on while /clock stands still
        period_s = min(_TICK_S, max(cfg["chunk_s"] / 2, cfg["lead_s"] / 4))
        if self.sim_time:
            self.create_timer(period_s, self._tick,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.create_timer(period_s, self._tick)
        self.get_logger().info(f"road: {self.road.describe()} at {cfg['speed_kmh']:g} km/h, "
                               f"{'unbounded' if n_total is None else n_total} samples")
        self._tick()

    def horizon(self) -> int:
        """The last sample index [-] to have published by now: ``lead_s`` ahead of the wall
        clock since the node started, or with ``use_sim_time`` of the plant's simulated time
        (see the module docstring)."""
        lead_s = self.cfg["lead_s"]
        if not self.sim_time:
            return int((time.monotonic() - self.t_start + lead_s) / self.dt_s)
        now_ns = self.get_clock().now().nanoseconds
        if now_ns <= 0:                   # no /clock yet: the drive has not started
            return int(lead_s / self.dt_s)
        # the plant's sample k at /clock now_ns is at most next_k, so its start
        # now_ns - k dt is at least this bound; the greatest bound seen is the tightest
        lo = now_ns - self.next_k * self.dt_ns
        if self._t0_sim_ns is None or lo > self._t0_sim_ns:
            self._t0_sim_ns = lo
        # in whole samples (a float quotient of 8.1 s / 1 ms truncates to 8099)
        return (now_ns - self._t0_sim_ns) // self.dt_ns + int(round(lead_s / self.dt_s))

    def _tick(self) -> None:
        horizon = self.horizon()
        publish = self.pub.publish
        while self.next_k <= horizon and (self.n_total is None or self.next_k < self.n_total):
            i = (self.next_k - self._block_k0) // self.chunk
            if i >= len(self._block):
                self._encode_block(self.next_k)
                i = 0
            publish(self._block[i])
            self._block[i] = b""          # published: the DDS history keeps it
            self.next_k += self.chunk if self.n_total is None else min(
                self.chunk, self.n_total - self.next_k)
        now_ns = time.monotonic_ns()
        if now_ns >= self._next_diag_ns:
            self._next_diag_ns = now_ns + _DIAG_PERIOD_NS
            self._publish_diagnostics()

    def _encode_block(self, k0: int) -> None:
        """Compute and encode the chunks of samples ``k0 ..`` (one block, or to the end)."""
        n = self.block_chunks * self.chunk
        if self.n_total is not None:
            n = min(n, self.n_total - k0)
        z = road_time_series(self.road, self.cfg["speed_kmh"], self.dt_s, n, start_index=k0)
        self._block = self.encoder.encode(z, k0, self.chunk)
        self._block_k0 = k0

    def _publish_diagnostics(self) -> None:
        c = self.cfg
        done = self.n_total is not None and self.next_k >= self.n_total
        self.diag.publish(OK, "end of road published" if done else "publishing", {
            "road": self.road.describe(), "road_class": c["road_class"], "seed": c["seed"],
            "speed_kmh": c["speed_kmh"], "dt_s": self.dt_s, "samples_published": self.next_k,
            "samples_total": self.n_total if self.n_total is not None else "unbounded",
            "road_csv": c["road_csv"], "road_events": c["road_events"]})


def road_from_params(cfg: dict) -> SyntheticRoad | MeasuredRoad:
    """The road the node's parameters ``cfg`` (``{name: value}`` of :data:`ROAD_PARAMS`)
    describe: the CSV road when ``road_csv`` is set, else the synthetic one, with the
    events of ``road_events`` on top. Raises :class:`~road_profile.errors.RoadError`."""
    events = parse_events(cfg["road_events"])
    if cfg["road_csv"]:
        return MeasuredRoad.from_csv(cfg["road_csv"], events=events)
    return SyntheticRoad(RoadSpec(
        road_class=cfg["road_class"], seed=cfg["seed"], n_min_cycles_m=cfg["n_min_cycles_m"],
        n_max_cycles_m=cfg["n_max_cycles_m"], n_harmonics=cfg["n_harmonics"], events=events))


class ChunkEncoder:
    """CDR of /road/profile chunks (trajectory_msgs/JointTrajectory), many at once.

    A chunk is ``header`` (zero stamp, empty frame), ``joint_names = ["road"]`` and one
    point per sample with ``positions = [zeta_k]``, empty velocities, accelerations and
    effort, and ``time_from_start = k dt``. All chunks of ``n`` points have the same byte
    layout, so a template is serialised once per ``n`` by rclpy and the values are written
    into copies of it with numpy. ``tests/test_road.py`` checks the bytes against
    ``rclpy.serialization`` both ways.

    Parameters
    ----------
    dt_ns : int
        Sample period [ns].
    """

    def __init__(self, dt_ns: int) -> None:
        self.dt_ns = int(dt_ns)
        self._templates: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    @staticmethod
    def template(n: int) -> tuple[bytes, list[int], list[int]]:
        """CDR of an ``n``-point chunk (rclpy's own serializer, not a hand-written one) and
        the byte offsets of each point's ``positions[0]`` (float64) and
        ``time_from_start.sec`` (int32, nanosec follows).

        The offsets are found, not computed: the template is serialised once with a distinct
        sentinel in every field that varies, and each sentinel is located in the bytes.
        """
        from builtin_interfaces.msg import Duration
        from rclpy.serialization import serialize_message
        from trajectory_msgs.msg import JointTrajectoryPoint
        msg = JointTrajectory()
        msg.joint_names = ["road"]
        marks = [(float(1e300 * (1 + i)), 0x7A000000 + i, 0x7B000000 + i) for i in range(n)]
        msg.points = [JointTrajectoryPoint(positions=[z], time_from_start=Duration(
            sec=sec, nanosec=ns)) for z, sec, ns in marks]
        raw = serialize_message(msg)
        pos, secs = [], []
        for z, sec, ns in marks:
            pos.append(find_unique(raw, struct.pack("<d", z), "JointTrajectory.positions"))
            secs.append(find_unique(raw, struct.pack("<iI", sec, ns),
                                    "JointTrajectory.time_from_start"))
        # serialize_message over-allocates its buffer: the message ends with the last
        # point's time_from_start; the padding after the two strings is left as rclpy wrote
        # it (CDR readers skip padding)
        tpl = bytearray(raw[:secs[-1] + 8])
        for at in pos:
            tpl[at:at + 8] = bytes(8)
        for at in secs:
            tpl[at:at + 8] = bytes(8)
        return bytes(tpl), pos, secs

    def encode(self, z_m: np.ndarray, k0: int, chunk: int) -> list[bytes]:
        """Chunks of ``chunk`` samples (the last one may be shorter) of the road samples
        ``z_m`` [m], whose first sample has index ``k0``: one ``bytes`` per chunk."""
        z = np.asarray(z_m, dtype="<f8")
        n_full = z.size // chunk
        out: list[bytes] = []
        if n_full:
            rows = self._fill(z[:n_full * chunk].reshape(n_full, chunk), k0, chunk)
            out.extend(r.tobytes() for r in rows)
        rest = z.size - n_full * chunk
        if rest:
            rows = self._fill(z[n_full * chunk:].reshape(1, rest), k0 + n_full * chunk, chunk)
            out.append(rows[0].tobytes())
        return out

    def _fill(self, z: np.ndarray, k0: int, chunk: int) -> np.ndarray:
        m, n = z.shape
        t = self._templates.get(n)
        if t is None:
            raw, pos, sec = self.template(n)
            t = self._templates[n] = (np.frombuffer(raw, np.uint8), np.array(pos),
                                      np.array(sec))
        tpl, pos, sec = t
        rows = np.tile(tpl, (m, 1))
        k = k0 + chunk * np.arange(m, dtype=np.int64)[:, None] + np.arange(n, dtype=np.int64)
        t_ns = k * self.dt_ns
        s, ns = np.divmod(t_ns, 1_000_000_000)
        for i in range(n):
            rows[:, pos[i]:pos[i] + 8] = _bytes_of(z[:, i], "<f8")
            rows[:, sec[i]:sec[i] + 4] = _bytes_of(s[:, i], "<i4")
            rows[:, sec[i] + 4:sec[i] + 8] = _bytes_of(ns[:, i], "<u4")
        return rows


def _bytes_of(values: np.ndarray, dtype: str) -> np.ndarray:
    """(m,) values as an (m, itemsize) uint8 array of their little-endian bytes."""
    a = np.ascontiguousarray(values, dtype=dtype)
    return a.view(np.uint8).reshape(a.size, a.itemsize)


def main(args=None) -> int:
    return run_node(RoadNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

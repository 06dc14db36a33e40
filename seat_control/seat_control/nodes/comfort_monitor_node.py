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

The work is :class:`seat_control.comfort.monitor.MonitorCore` (no ROS): this node declares
the parameters, takes the samples, publishes what the core computes and logs it.

CPU (the node shares a 2-core machine with the 1 kHz loop): one timer (``_DRAIN_S``, at
most 100 ms) takes every pending IMU sample as raw CDR bytes (no Python message objects)
and hands the batch to :meth:`~seat_control.comfort.monitor.MonitorCore.push_raw`, which
decodes it with numpy, checks it as array operations and weights it in one block; the same
tick publishes the metrics when due (``publish_rate_hz``) and the diagnostics once a second
(:class:`~seat_control.comfort.monitor.TickSchedule`).
"""
from __future__ import annotations

import time
from pathlib import Path

from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from seat_control.comfort.monitor import (FINAL_METRIC_NAMES, METRIC_NAMES, MonitorCore,
                                          TickSchedule, fresh_bag_dir)
from seat_common.interfaces import FRAME_SEAT, RECORDED_PUB, RECORDED_SUB, RECORDED_TOPICS, TOPICS
from seat_common.node import (OK, WARN, Diagnostics, StartupError, apply_rt_params,
                                   declare_params, qos_profile, run_node)
from seat_common.polling import PolledSubscription
from seat_sim.params import GRAVITY_M_S2
from seat_common.paramspec import RT_PARAMS, ParamSpec

__all__ = ["ComfortMonitorNode", "MONITOR_PARAMS", "main"]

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

#: Longest time between two drains of the IMU queue [s] (100 samples at 1 kHz; the DDS
#: queue holds RECORDED_SUB.depth = 2000).
_DRAIN_S = 0.1
#: Most samples one drain takes (more stay queued for the next tick).
_DRAIN_LIMIT = 5000
_LEVELS = {"OK": OK, "WARN": WARN}


class ComfortMonitorNode(Node):
    """The ``comfort_monitor`` node: the rclpy side of :class:`MonitorCore`."""

    def __init__(self) -> None:
        super().__init__("comfort_monitor")
        cfg = declare_params(self, MONITOR_PARAMS)
        self.cfg = cfg
        apply_rt_params(self, cfg)
        try:
            self.core = MonitorCore(
                cfg["fs_hz"], exposure_h=cfg["exposure_h"],
                gravity_m_s2=cfg["gravity_m_s2"] if cfg["remove_gravity"] else 0.0,
                frame_id=cfg["frame_id"], max_future_s=cfg["max_future_s"],
                waiting_for=TOPICS.imu)
        except ValueError as exc:
            raise StartupError(f"comfort_monitor: {exc}") from None
        q = qos_profile(RECORDED_PUB)
        self.pub_aw = self.create_publisher(Float64, TOPICS.aw, q)
        self.pubs = {name: self.create_publisher(Float64, getattr(TOPICS, name), q)
                     for name in METRIC_NAMES}
        self.diag = Diagnostics(self)
        self.bag = self._open_bag(cfg["bag_dir"]) if cfg["bag_dir"] else None
        # IMU samples are taken as raw CDR in batches from one timer (one executor wake-up
        # per ~100 samples); the DDS queue (depth 2000) holds them in between.
        self.imu_sub = PolledSubscription(self, Imu, TOPICS.imu, qos_profile(RECORDED_SUB),
                                          raw=True)
        self.aw_msg = Float64()
        self.schedule = TickSchedule(cfg["publish_rate_hz"], drain_s=_DRAIN_S)
        self.create_timer(self.schedule.period_s, self._tick)

    def _tick(self) -> None:
        self._drain_imu()
        metrics_due, diag_due = self.schedule.tick()
        if metrics_due:
            self._publish_metrics()
        if diag_due:
            self._publish_diagnostics()

    def _open_bag(self, bag_dir: str):
        from seat_common.bag.qos import QosProfile
        from seat_common.bag.writer import BagWriter  # the shared rosbag2 MCAP writer
        base = fresh_bag_dir(bag_dir)
        if str(base) != str(Path(bag_dir)):
            self.get_logger().warning(f"{bag_dir} holds an earlier bag; logging to {base}")
        try:
            w = BagWriter(str(base), chunk_duration_s=self.cfg["chunk_duration_s"])
            w.open()
        except ValueError as exc:
            raise StartupError(f"comfort_monitor: {exc}") from None
        ns = self.get_namespace().rstrip("/")
        self._bag_names = {}
        pubs = {"aw": self.pub_aw, **self.pubs, "diagnostics": self.diag.publisher}
        for name in ("aw",) + METRIC_NAMES + ("diagnostics",):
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
        if not datas:
            return
        aw = self.core.push_raw(datas, self.get_clock().now().nanoseconds)
        if self.cfg["publish_weighted"]:
            msg = self.aw_msg
            for v in aw.tolist():
                msg.data = v
                self.pub_aw.publish(msg)
                if self.bag is not None:
                    self._log("aw", msg, time.time_ns())

    # ------------------------------------------------------------------ output
    def _publish_metrics(self) -> None:
        if not self.core.has_samples:
            return
        now = time.time_ns()
        for name, v in self.core.metric_values().items():
            msg = Float64(data=v)
            self.pubs[name].publish(msg)
            self._log(name, msg, now)
        if self.bag is not None:
            self.bag.flush_due()

    def _publish_diagnostics(self) -> None:
        st = self.core.status()
        arr = self.diag.publish(_LEVELS[st.level], st.message, st.values,
                                name="seatstack: comfort")
        self._log("diagnostics", arr, time.time_ns())

    def on_exit(self) -> None:
        try:
            self._drain_imu()
            if self.core.has_samples and self.context.ok():
                self._publish_metrics()       # final values, also into the bag
                self._publish_diagnostics()
        except Exception:  # context already shut down by SIGINT: log the finals directly
            if self.bag is not None:
                now = time.time_ns()
                for name, v in self.core.metric_values(FINAL_METRIC_NAMES).items():
                    self._log(name, Float64(data=v), now)
        finally:
            if self.bag is not None:
                self.bag.close()
                self.bag = None


def main(args=None) -> int:
    return run_node(ComfortMonitorNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

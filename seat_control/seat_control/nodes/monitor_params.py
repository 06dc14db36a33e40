"""The comfort monitor's ROS parameters (no rclpy, no scipy): the launcher validates params
files with them without loading the node."""
from __future__ import annotations

from seat_common.interfaces import FRAME_SEAT
from seat_common.paramspec import RT_PARAMS, ParamSpec
from seat_sim.params import GRAVITY_M_S2

__all__ = ["MONITOR_PARAMS"]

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

"""The driver node's ROS parameters (no rclpy): the launcher validates params files with them
without loading the node."""
from __future__ import annotations

from seat_common.interfaces import COMMAND_TIMEOUT_S, FRAME_SEAT
from seat_common.paramspec import LIFECYCLE_PARAMS, RT_PARAMS, ParamSpec
from seat_hardware.transport import DEFAULT_PORT
from seat_sim.params import TABLE1

__all__ = ["DRIVER_PARAMS"]

DRIVER_PARAMS = (
    ParamSpec("transport", "udp", "link to the actuator controller", choices=("udp", "serial")),
    ParamSpec("host", "127.0.0.1", "udp: the actuator controller's address"),
    ParamSpec("port", DEFAULT_PORT, "udp: the actuator controller's port", "", lo=1,
              hi=65535),
    ParamSpec("local_port", 0, "udp: local port to bind (0 = any free port)", "", lo=0,
              hi=65535),
    ParamSpec("device", "", "serial: tty device (/dev/ttyUSB0, /dev/ttyACM0, a pty)"),
    ParamSpec("baud", 0, "serial: line speed (0 = leave as is: pty, USB CDC-ACM)", "baud",
              lo=0, hi=4000000),
    ParamSpec("rate_hz", 1000.0, "the controller's sample rate (checked against its status)",
              "Hz", lo=10.0, hi=10000.0),
    ParamSpec("command_timeout_s", COMMAND_TIMEOUT_S,
              "no fresh command for this long: command passive (u = 0) and report ERROR",
              "s", lo=0.0005, hi=1.0),
    ParamSpec("link_timeout_s", 0.05,
              "no measurement for this long: link lost, report ERROR, command passive", "s",
              lo=0.002, hi=10.0),
    ParamSpec("link_window_frames", 200, "frames in the link-quality window", "", lo=10,
              hi=100000),
    ParamSpec("link_error_limit", 0.05,
              "link fault (command passive) above this fraction of lost, corrupt or "
              "reordered frames in the window", "", lo=0.0, lo_open=True, hi=1.0),
    ParamSpec("ka", TABLE1.ka, "actuator steady-state gain: force per unit command",
              "N per control unit", lo=0.0, lo_open=True),
    ParamSpec("force_limit_n", TABLE1.ka, "largest force setpoint sent (lower it for "
              "bring-up)", "N", lo=0.0, lo_open=True),
    ParamSpec("command_mode", "force", "what command frames carry",
              choices=("force", "normalized")),
    ParamSpec("duration_s", 0.0, "stop after this much device time (0 = until the device "
              "ends the drive, or stopped)", "s", lo=0.0),
    ParamSpec("accel_noise_std", 0.0, "accelerometer noise standard deviation (reported as "
              "the IMU covariance)", "m/s^2", lo=0.0, hi=10.0),
    ParamSpec("frame_id", FRAME_SEAT, "frame of /seat/imu and /seat/state"),
    ParamSpec("wait_for_graph_s", 30.0,
              "wait this long for the actuator controller and the graph before starting", "s",
              lo=0.0),
    ParamSpec("require_controller", True,
              "start only once a command publisher and a state subscriber exist"),
    ParamSpec("min_subscribers", 1,
              "start only once /seat/state and /seat/imu each have this many subscribers",
              "", lo=0, hi=100),
    ParamSpec("lockstep", False,
              "the device steps only once it has the answer (emulator --lockstep): publish "
              "/clock, let the reliable readers catch up every 250 samples, and do not "
              "count the device's silence as a lost link while an answer is outstanding"),
    ParamSpec("publish_raw", False,
              "also publish the measured stroke (seat/stroke) when the device sends its plant "
              "state (without it, seat/stroke is published exactly when it does not)"),
) + LIFECYCLE_PARAMS + RT_PARAMS

"""Parameters of the ``seat_canopen`` driver node (no rclpy: the launcher validates a run's
parameters with these before any node starts)."""
from __future__ import annotations

from seat_common.interfaces import COMMAND_TIMEOUT_S, FRAME_SEAT
from seat_common.paramspec import RT_PARAMS, ParamSpec
from seat_common.publisher_pin import PIN_PARAM
from seat_sim.params import TABLE1

from ..drive import EDS_PATH
from ..link import LinkConfig

try:
    from seat_common.paramspec import LIFECYCLE_PARAMS
except ImportError:   # seat_common.lifecycle's, without the rclpy that module imports
    LIFECYCLE_PARAMS = (ParamSpec(
        "autostart", True, "configure and activate at start-up; false: wait for the "
        "lifecycle transitions (seatstack lifecycle NODE configure|activate)"),)

__all__ = ["CANOPEN_PARAMS", "link_config"]

_L = LinkConfig()

CANOPEN_PARAMS = (
    ParamSpec("interface", "socketcand", "python-can interface (socketcan, slcan, socketcand)"),
    ParamSpec("channel", "can0", "python-can channel (can0, /dev/ttyACM0, socket://HOST:PORT)"),
    ParamSpec("bitrate", 1000000, "CAN bit rate (socketcand: the daemon's own)", "bit/s",
              lo=10000, hi=1000000),
    ParamSpec("bus_options", "", "more can.Bus arguments, KEY=VALUE,... (socketcand: "
              "host=,port=,tcp_tune=true)"),
    ParamSpec("eds", EDS_PATH, "the drive's EDS file"),
    ParamSpec("node_id", _L.node_id, "the drive's CANopen node id", "", lo=1, hi=127),
    ParamSpec("host_node_id", _L.host_node_id, "this host's node id (its heartbeat COB-ID is "
              "0x700 + this)", "", lo=1, hi=127),
    ParamSpec("vendor_id", 0, "expected 0x1018:1 (0: not checked)", "", lo=0, hi=0xFFFFFFFF),
    ParamSpec("product_code", 0, "expected 0x1018:2 (0: not checked)", "", lo=0,
              hi=0xFFFFFFFF),
    ParamSpec("revision", 0, "expected 0x1018:3 (0: not checked)", "", lo=0, hi=0xFFFFFFFF),
    ParamSpec("rate_hz", 1000.0, "SYNC rate: the drive's cycle", "Hz", lo=10.0, hi=5000.0),
    ParamSpec("command_timeout_s", COMMAND_TIMEOUT_S, "the device rules' command timeout",
              "s", lo=0.0005, hi=1.0),
    ParamSpec("ka", TABLE1.ka, "actuator force at u = 1", "N", lo=0.0, lo_open=True),
    ParamSpec("heartbeat_ms", _L.heartbeat_ms, "this host's heartbeat period", "ms", lo=1,
              hi=10000),
    ParamSpec("consumer_ms", _L.consumer_ms, "the drive's consumer time of this host's "
              "heartbeat (0x1016): silence this long and the drive stops its torque", "ms",
              lo=1, hi=65535),
    ParamSpec("drive_heartbeat_ms", _L.drive_heartbeat_ms, "the drive's heartbeat period "
              "(0x1017)", "ms", lo=1, hi=65535),
    ParamSpec("drive_timeout_ms", _L.drive_timeout_ms, "the drive's heartbeat lost after this: "
              "passive", "ms", lo=1, hi=65535),
    ParamSpec("abort_option", _L.abort_option, "0x6007 on heartbeat loss: 1 fault, 2 disable "
              "voltage, 3 quick stop", "", lo=1, hi=3),
    ParamSpec("max_torque_pm", _L.max_torque_pm, "torque limit 0x6072", "per mille of 0x6076",
              lo=1, hi=32767),
    ParamSpec("state_block", True, "map the emulator's plant state (TPDOs 4-11); false for a "
              "real drive: /seat/state carries NaN positions and /seat/stroke the stroke"),
    ParamSpec("sdo_timeout_s", _L.sdo_timeout_s, "SDO answer timeout", "s", lo=0.01, hi=10.0),
    ParamSpec("duration_s", 0.0, "stop after this much drive time (0 = until stopped)", "s",
              lo=0.0),
    ParamSpec("accel_noise_std", 0.0, "accelerometer noise std reported as covariance",
              "m/s^2", lo=0.0, hi=10.0),
    ParamSpec("frame_id", FRAME_SEAT, "frame of /seat/imu, /seat/state and the commands"),
    ParamSpec("wait_for_graph_s", 30.0, "wait this long for the controller and the "
              "subscribers after activate", "s", lo=0.0),
    ParamSpec("require_controller", True, "enable only once a command publisher and a state "
              "subscriber exist"),
    ParamSpec("min_subscribers", 1, "enable only once /seat/state and /seat/imu each have "
              "this many subscribers", "", lo=0, hi=100),
    ParamSpec("lockstep", False, "send the next SYNC only once the controller has answered "
              "the newest sample; publish /clock"),
    ParamSpec("clock_period_s", 0.05, "lockstep: publish /clock every this much drive time",
              "s", lo=0.0, hi=1.0),
    PIN_PARAM,
) + RT_PARAMS + LIFECYCLE_PARAMS


def link_config(cfg: dict) -> LinkConfig:
    """The link of the node's parameters ``cfg``."""
    keys = LinkConfig.__dataclass_fields__
    return LinkConfig(**{k: cfg[k] for k in keys if k in cfg})

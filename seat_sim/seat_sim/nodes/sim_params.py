"""The ``seat_sim`` node's parameters as plain values (no rclpy), for the node and the
launcher (which validates a params file with them before anything starts)."""
from __future__ import annotations

from seat_common.interfaces import COMMAND_TIMEOUT_S, FRAME_SEAT
from seat_common.lockstep import LOCKSTEP_CLOCK_PARAM
from seat_common.paramspec import LIFECYCLE_PARAMS, RT_PARAMS, ParamSpec
from seat_common.publisher_pin import PIN_PARAM
from seat_sim.paramspec import PLANT_PARAMS

__all__ = ["SIM_PARAMS"]

SIM_PARAMS = PLANT_PARAMS + (
    ParamSpec("rate_hz", 1000.0, "plant step rate", "Hz", lo=10.0, hi=10000.0),
    ParamSpec("command_timeout_s", COMMAND_TIMEOUT_S,
              "apply u = 0 when no fresh command arrived for this long", "s", lo=0.0005,
              hi=1.0),
    ParamSpec("command_grace_s", 0.0005,
              "at a deadline, wait up to this long for the command answering the last state "
              "before holding the previous one (a missed step)", "s", lo=0.0, hi=0.0009),
    ParamSpec("duration_s", 0.0, "stop after this much simulated time (0 = until stopped)",
              "s", lo=0.0),
    ParamSpec("accel_noise_std", 0.0, "accelerometer white-noise standard deviation", "m/s^2",
              lo=0.0, hi=10.0),
    ParamSpec("accel_bias", 0.0, "accelerometer bias", "m/s^2", lo=-10.0, hi=10.0),
    ParamSpec("noise_seed", 0, "seed of the sensor-noise generator", "", lo=0),
    ParamSpec("frame_id", FRAME_SEAT, "frame of /seat/imu and /seat/state"),
    ParamSpec("wait_for_graph_s", 30.0,
              "wait this long for the road (and controller) before starting", "s", lo=0.0),
    ParamSpec("require_controller", True,
              "start stepping only once a command publisher and a state subscriber exist"),
    PIN_PARAM,
    ParamSpec("first_answer_wait_s", 10.0,
              "real time: publish state 0 and start the clock only once its answer has come "
              "(a clean start), waiting at most this long (0 = do not wait)", "s", lo=0.0,
              hi=120.0),
    ParamSpec("timing_file", "",
              "write per-step wake times and command latencies to this .npz at the end "
              "(for `seatstack bench`; needs duration_s > 0)"),
    ParamSpec("lockstep", False,
              "simulated time: publish /clock and step k -> k+1 as soon as the command "
              "answering state k has arrived, not on the wall clock (seatstack run --lockstep)"),
    LOCKSTEP_CLOCK_PARAM,
    ParamSpec("lockstep_wait_s", 10.0,
              "lockstep: wall-clock time to wait for an answer before stepping on without it "
              "(the command timeout then runs in simulated time)", "s", lo=0.001, hi=60.0),
    ParamSpec("min_subscribers", 1,
              "start stepping only once /seat/state and /seat/imu each have this many "
              "subscribers (the launcher sets 2: controller or monitor, plus the recorder)",
              "", lo=0, hi=100),
) + RT_PARAMS + LIFECYCLE_PARAMS

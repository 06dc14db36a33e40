"""The graph's interface contract, as plain values (no rclpy): topic names, QoS, frames.

Every node and the launcher take their names from here; docs/interfaces.md describes them.
QoS: publishers on the 1 kHz path offer RELIABLE (so the recorder can record every sample);
the control-path subscribers (controller on state, simulator on command) ask BEST_EFFORT depth
1, which is compatible and never queues stale samples.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Topics", "TOPICS", "QosSpec", "CONTROL_PUB", "CONTROL_SUB", "LOCKSTEP_SUB",
           "CLOCK_QOS", "RECORDED_PUB", "RECORDED_SUB",
           "ROAD_QOS", "FRAME_SEAT", "FRAME_BODY", "COMMAND_TIMEOUT_S", "STATE_JOINTS",
           "RECORDED_TOPICS", "APPLIED_FRESH", "APPLIED_HELD", "APPLIED_PASSIVE",
           "APPLIED_REFUSED", "APPLIED_CONFLICT", "APPLIED_INACTIVE", "APPLIED_FOREIGN",
           "APPLIED_REASONS",
           "CMD_NOTICE_PASSIVE", "CMD_FALLBACK_LQR"]


@dataclass(frozen=True)
class Topics:
    """Topic names. Relative names resolve in the node's namespace (``--namespace``), so in
    the root namespace ``seat/imu`` is ``/seat/imu``; /diagnostics is absolute, as in ROS."""

    road: str = "road/profile"              # trajectory_msgs/JointTrajectory (chunks)
    imu: str = "seat/imu"                   # sensor_msgs/Imu
    state: str = "seat/state"               # sensor_msgs/JointState
    command: str = "seat/actuator_cmd"      # geometry_msgs/Vector3Stamped (vector.z = u)
    applied: str = "seat/applied"           # geometry_msgs/Vector3Stamped, the plant's record
    tyre: str = "bus/tyre_force"            # geometry_msgs/WrenchStamped (force.z = Z_dyn)
    floor_imu: str = "bus/floor_imu"        # sensor_msgs/Imu, seat-floor accelerometer
    stroke: str = "seat/stroke"             # sensor_msgs/JointState, measured z1 - z2 [m], Fa [N]
    diagnostics: str = "/diagnostics"        # diagnostic_msgs/DiagnosticArray
    aw: str = "comfort/aw"                  # std_msgs/Float64, weighted accel [m/s^2]
    running_rms: str = "comfort/running_rms"
    aw_rms: str = "comfort/aw_rms"
    mtvv: str = "comfort/mtvv"
    vdv: str = "comfort/vdv"
    crest_factor: str = "comfort/crest_factor"


TOPICS = Topics()

#: Topics the launcher records (relative names, resolved in the graph's namespace), with types.
RECORDED_TOPICS = {
    TOPICS.road: "trajectory_msgs/msg/JointTrajectory",
    TOPICS.imu: "sensor_msgs/msg/Imu",
    TOPICS.state: "sensor_msgs/msg/JointState",
    TOPICS.command: "geometry_msgs/msg/Vector3Stamped",
    TOPICS.applied: "geometry_msgs/msg/Vector3Stamped",
    TOPICS.tyre: "geometry_msgs/msg/WrenchStamped",
    TOPICS.floor_imu: "sensor_msgs/msg/Imu",
    TOPICS.stroke: "sensor_msgs/msg/JointState",
    TOPICS.diagnostics: "diagnostic_msgs/msg/DiagnosticArray",
    TOPICS.aw: "std_msgs/msg/Float64",
    TOPICS.running_rms: "std_msgs/msg/Float64",
    TOPICS.aw_rms: "std_msgs/msg/Float64",
    TOPICS.mtvv: "std_msgs/msg/Float64",
    TOPICS.vdv: "std_msgs/msg/Float64",
    TOPICS.crest_factor: "std_msgs/msg/Float64",
}

#: ``/seat/actuator_cmd`` ``vector.x``: 0 for an answer to a state; this value marks the
#: controller's fail-passive notice (u = 0 sent when its state input went stale, stamped with
#: the last state it answered). A notice is never applied as an answer: after a stall of the
#: plant it would otherwise replace the real answer in a depth-1 queue.
CMD_NOTICE_PASSIVE = 1.0
#: ``/seat/actuator_cmd`` ``vector.y``: 0 for the controller's own law; this value marks an
#: answer of the MPC that is the LQR command instead, because the solve overran its time
#: budget (the node counts them in ``mpc_fallbacks``).
CMD_FALLBACK_LQR = 1.0

#: ``/seat/applied``: what the plant applied over each step k -> k+1, one message per step,
#: stamped with the stamp of state k. ``vector.z`` = the normalised command u applied [-],
#: ``vector.x`` = why (one of these codes), ``vector.y`` = the age of the command applied,
#: in steps (0 = fresh; -1 = none ever received). docs/interfaces.md.
APPLIED_FRESH = 0     # the command computed from state k
APPLIED_HELD = 1      # no fresh command: the last one held (a missed step)
APPLIED_PASSIVE = 2   # no fresh command for command_timeout_s (or none yet): u = 0
APPLIED_REFUSED = 3   # the command answering state k was refused (NaN, wrong frame): held
APPLIED_CONFLICT = 4  # several publishers on the command topic: u = 0 (not produced since
#                       the plant pins its controller's publisher: see APPLIED_FOREIGN)
APPLIED_INACTIVE = 5  # the plant's command path is not active (lifecycle, lockstep start): u = 0
APPLIED_FOREIGN = 6   # a command of a publisher other than the pinned controller was refused
#                       since the last step; u is the controller's (fresh or held), unchanged
APPLIED_REASONS = {APPLIED_FRESH: "fresh", APPLIED_HELD: "held", APPLIED_PASSIVE: "passive",
                   APPLIED_REFUSED: "refused", APPLIED_CONFLICT: "conflict",
                   APPLIED_INACTIVE: "inactive", APPLIED_FOREIGN: "foreign_publisher"}

#: JointState names of /seat/state: position [m], velocity [m/s], effort [N].
#: seat: z1, z1dot, Fa (actuator force); body: z2, z2dot, 0; wheel: z3, z3dot, Z_dyn.
STATE_JOINTS = ("seat", "body", "wheel")

FRAME_SEAT = "seat_link"
FRAME_BODY = "bus_body"

#: Default command timeout [s]: no fresh command for this long -> the plant applies u = 0.
COMMAND_TIMEOUT_S = 0.010


@dataclass(frozen=True)
class QosSpec:
    """QoS as plain values; ``seat_common.node.qos_profile`` turns it into rclpy QoS."""

    reliability: str = "reliable"      # "reliable" | "best_effort"
    durability: str = "volatile"       # "volatile" | "transient_local"
    depth: int = 10


CONTROL_PUB = QosSpec("reliable", "volatile", 10)
CONTROL_SUB = QosSpec("best_effort", "volatile", 1)
#: Control-path subscribers in lockstep (the plant waits for every answer): no sample lost.
LOCKSTEP_SUB = QosSpec("reliable", "volatile", 1)
#: /clock in lockstep, as ROS 2 simulators offer it (rclpy's time source subscribes with it).
CLOCK_QOS = QosSpec("best_effort", "volatile", 1)
RECORDED_PUB = QosSpec("reliable", "volatile", 1000)  # 1 s of history: recorder lag
#: Subscribers that must see every sample (monitor, recorder): reliable with a deep queue.
RECORDED_SUB = QosSpec("reliable", "volatile", 2000)
#: Road chunks: reliable, transient-local, 30 s of the default 10 ms chunks kept for late joiners.
ROAD_QOS = QosSpec("reliable", "transient_local", 3000)

"""Message builders shared by the plant adapters (simulator and driver) and the controller:
the reusable messages and the pre-serialised templates of the 1 kHz topics
(docs/interfaces.md lists the fields)."""
from __future__ import annotations

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import Imu, JointState

from .cdrtemplate import CdrTemplate
from .interfaces import STATE_JOINTS

__all__ = ["imu_message", "imu_template", "state_template", "vector_template",
           "tyre_template", "TYRE_FRAME"]

TYRE_FRAME = "wheel"   # frame of /bus/tyre_force


def imu_message(frame_id: str, accel_noise_std: float) -> Imu:
    """A reusable ``sensor_msgs/Imu`` of a z accelerometer only: no orientation estimate and
    no gyro (covariance[0] = -1, as REP 145 says), acceleration variance
    ``accel_noise_std**2`` [(m/s^2)^2] on the diagonal."""
    m = Imu()
    m.header.frame_id = frame_id
    m.orientation_covariance[0] = -1.0
    m.angular_velocity_covariance[0] = -1.0
    var = accel_noise_std ** 2
    m.linear_acceleration_covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]
    return m


def imu_template(frame_id: str, accel_noise_std: float) -> CdrTemplate:
    """:func:`imu_message` as a template; encode(sec, nanosec, a_z [m/s^2])."""
    return CdrTemplate(imu_message(frame_id, accel_noise_std), ["linear_acceleration.z"])


def state_template(frame_id: str) -> CdrTemplate:
    """``sensor_msgs/JointState`` of /seat/state (joints ``STATE_JOINTS``); encode(sec,
    nanosec, z1, z2, z3 [m], z1', z2', z3' [m/s], f_a [N], 0.0, tyre force [N])."""
    m = JointState()
    m.header.frame_id = frame_id
    m.name = list(STATE_JOINTS)
    m.position = m.velocity = m.effort = [0.0, 0.0, 0.0]
    return CdrTemplate(m, [f"{s}[{i}]" for s in ("position", "velocity", "effort")
                           for i in range(3)])


def vector_template(frame_id: str) -> CdrTemplate:
    """``geometry_msgs/Vector3Stamped`` (/seat/actuator_cmd, /seat/applied); encode(sec,
    nanosec, x, y, z)."""
    m = Vector3Stamped()
    m.header.frame_id = frame_id
    return CdrTemplate(m, ["vector.x", "vector.y", "vector.z"])


def tyre_template() -> CdrTemplate:
    """``geometry_msgs/WrenchStamped`` of /bus/tyre_force in frame ``TYRE_FRAME``;
    encode(sec, nanosec, F_z [N])."""
    m = WrenchStamped()
    m.header.frame_id = TYRE_FRAME
    return CdrTemplate(m, ["wrench.force.z"])

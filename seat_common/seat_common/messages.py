"""Message builders shared by the plant adapters (simulator and driver)."""
from __future__ import annotations

from sensor_msgs.msg import Imu

__all__ = ["imu_message"]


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

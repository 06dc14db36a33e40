"""The driver node's sample publishers: one device measurement as the simulator's messages
(/seat/imu, /bus/floor_imu, /seat/stroke, /bus/tyre_force, /seat/state) and one step's
record (/seat/applied), from pre-built messages (docs/interfaces.md)."""
from __future__ import annotations

import math

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import Imu, JointState

from seat_common.interfaces import FRAME_BODY, RECORDED_PUB, STATE_JOINTS, TOPICS
from seat_common.messages import TYRE_FRAME, imu_message
from seat_common.node import qos_profile
from seat_hardware.protocol import Measurement

__all__ = ["SamplePublishers"]

_NAN3 = [math.nan, math.nan, math.nan]


class SamplePublishers:
    """Publishers and messages of one plant adapter's samples.

    ``frame_id`` is the seat's frame, ``accel_noise_std`` [m/s^2] the IMU's reported noise;
    ``publish_raw`` publishes /seat/stroke even when the device sends its plant state.
    /bus/tyre_force exists once the device says it sends the plant state, /seat/stroke (a
    real seat's stroke sensor, the estimator's input) once it says it does not.
    """

    def __init__(self, node, frame_id: str, accel_noise_std: float,
                 publish_raw: bool) -> None:
        self._node = node
        self._qos = qos_profile(RECORDED_PUB)
        pub = node.create_publisher
        self.imu = pub(Imu, TOPICS.imu, self._qos)
        self.state = pub(JointState, TOPICS.state, self._qos)
        self.floor = pub(Imu, TOPICS.floor_imu, self._qos)
        self.applied_pub = pub(Vector3Stamped, TOPICS.applied, self._qos)
        self.tyre = None
        self.stroke = pub(JointState, TOPICS.stroke, self._qos) if publish_raw else None
        self.applied_msg = Vector3Stamped()
        self.applied_msg.header.frame_id = frame_id
        self.state_msg = JointState()
        self.state_msg.header.frame_id = frame_id
        self.state_msg.name = list(STATE_JOINTS)
        self.imu_msg = imu_message(frame_id, accel_noise_std)
        self.floor_msg = imu_message(FRAME_BODY, accel_noise_std)
        self.stroke_msg = JointState()
        self.stroke_msg.header.frame_id = FRAME_BODY
        self.stroke_msg.name = ["seat_stroke"]
        self.tyre_msg = WrenchStamped()
        self.tyre_msg.header.frame_id = TYRE_FRAME

    def device_found(self, emulated: bool) -> None:
        """Create the publishers the device's kind needs (emulator: plant state)."""
        if emulated and self.tyre is None:
            self.tyre = self._node.create_publisher(WrenchStamped, TOPICS.tyre, self._qos)
        if not emulated and self.stroke is None:
            self.stroke = self._node.create_publisher(JointState, TOPICS.stroke, self._qos)

    def publishers(self) -> list:
        """Every sample publisher that exists (for a flush)."""
        return [p for p in (self.state, self.imu, self.applied_pub, self.floor, self.tyre,
                            self.stroke) if p is not None]

    def applied(self, stamp_ns: int, why: int, age: int, u: float) -> None:
        """/seat/applied of one step: reason code, age [steps], u [-]."""
        msg = self.applied_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        v = msg.vector
        v.x, v.y, v.z = float(why), float(age), float(u)
        self.applied_pub.publish(msg)

    def sample(self, stamp_ns: int, m: Measurement) -> None:
        """One measurement, stamp [ns]: the measurements first, /seat/state last, all with
        the same stamp (the simulator's order: a controller that wakes on the state finds
        the rest)."""
        st = self.state_msg
        st.header.stamp.sec, st.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        imu = self.imu_msg
        imu.header.stamp = st.header.stamp
        imu.linear_acceleration.z = m.seat_accel_m_s2
        self.imu.publish(imu)
        fm = self.floor_msg
        fm.header.stamp = st.header.stamp
        fm.linear_acceleration.z = m.body_accel_m_s2
        self.floor.publish(fm)
        x = m.state
        if self.stroke is not None:
            sm = self.stroke_msg
            sm.header.stamp = st.header.stamp
            sm.position = [m.stroke_m]
            sm.effort = [m.actuator_force_n]
            self.stroke.publish(sm)
        if x is not None and self.tyre is not None:
            ty = self.tyre_msg
            ty.header.stamp = st.header.stamp
            ty.wrench.force.z = m.tyre_dyn_n
            self.tyre.publish(ty)
        if x is not None:
            st.position = [x[0], x[2], x[4]]
            st.velocity = [x[1], x[3], x[5]]
            st.effort = [x[6], 0.0, m.tyre_dyn_n]
        else:                            # real hardware: absolute positions not measured
            st.position = _NAN3
            st.velocity = _NAN3
            st.effort = [m.actuator_force_n, 0.0, math.nan]
        self.state.publish(st)

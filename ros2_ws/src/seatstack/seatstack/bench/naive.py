"""The naive baseline graph for ``seatstack bench``: the textbook rclpy way.

A plant stepped from a 1 kHz executor timer and a controller answering each state in a
subscription callback, both on a plain SingleThreadedExecutor with no real-time settings.
Same core, same topics, same QoS and the same timing record as the real nodes, so the only
difference is the loop architecture.
"""
from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from seat_control.controllers import feedback_command, make_controller
from seat_sim.discrete import discretize
from seat_common.interfaces import CONTROL_PUB, CONTROL_SUB, RECORDED_PUB, ROAD_QOS, TOPICS
from seat_sim.kernels import plant_step, seat_acceleration
from seat_sim.model import equilibrium_state
from seat_common.node import qos_profile
from seat_sim.params import GRAVITY_M_S2, TABLE1
from trajectory_msgs.msg import JointTrajectory


class NaiveSim(Node):
    def __init__(self, duration_s: float, timing_file: str) -> None:
        super().__init__("seat_sim")
        self.m = discretize(TABLE1, 1e-3)
        self.n = int(duration_s * 1000)
        self.timing_file = timing_file
        self.wake = np.zeros(self.n + 2, dtype=np.int64)
        self.lat = np.full(self.n + 2, -1, dtype=np.int64)
        self.pub_wall = np.zeros(self.n + 2, dtype=np.int64)
        self.road = np.zeros(self.n + 2)
        self.road_hi = -1
        self.ps = self.create_publisher(JointState, TOPICS.state, qos_profile(RECORDED_PUB))
        self.pi = self.create_publisher(Imu, TOPICS.imu, qos_profile(RECORDED_PUB))
        self.create_subscription(Vector3Stamped, TOPICS.command, self.on_cmd,
                                 qos_profile(CONTROL_SUB))
        self.create_subscription(JointTrajectory, TOPICS.road, self.on_road, qos_profile(ROAD_QOS))
        self.k = -1
        self.u = 0.0
        self.u_k = -1
        self.missed = 0
        self.stamp0 = 0
        self.x = None
        self.nxt = np.empty(7)
        self.finished = False
        self.timer = self.create_timer(1e-3, self.tick)

    def on_road(self, msg):
        for p in msg.points:
            k = (p.time_from_start.sec * 10**9 + p.time_from_start.nanosec) // 10**6
            if k < self.road.shape[0]:
                self.road[k] = p.positions[0]
                self.road_hi = max(self.road_hi, k)

    def on_cmd(self, msg):
        rel = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec - self.stamp0
        j, rem = divmod(rel, 10**6)
        if rem or j < 0 or j > self.k:
            return
        self.lat[j] = time.time_ns() - self.pub_wall[j]
        if j > self.u_k:
            self.u_k, self.u = j, msg.vector.z

    def tick(self):
        if self.finished:
            return
        if self.k < 0:
            if self.road_hi < 0 or self.ps.get_subscription_count() < 2:
                return
            self.x = equilibrium_state(self.road[0])
            self.stamp0 = self.get_clock().now().nanoseconds
            self.k = 0
        else:
            if self.u_k != self.k:
                self.missed += 1
            plant_step(self.m.Ad, self.m.Bd, self.m.Hd, self.x, self.u, self.road[self.k],
                       self.nxt)
            self.x, self.nxt = self.nxt, self.x
            self.k += 1
        k = self.k
        self.wake[k] = time.monotonic_ns()
        st = JointState()
        t = self.stamp0 + k * 10**6
        st.header.stamp.sec, st.header.stamp.nanosec = divmod(t, 10**9)
        st.name = ["seat", "body", "wheel"]
        x = self.x
        st.position = [x[0], x[2], x[4]]
        st.velocity = [x[1], x[3], x[5]]
        st.effort = [x[6], 0.0, 0.0]
        self.pub_wall[k] = time.time_ns()
        self.ps.publish(st)
        imu = Imu()
        imu.header = st.header
        imu.header.frame_id = "seat_link"
        imu.linear_acceleration.z = seat_acceleration(self.m.Ca, x) + GRAVITY_M_S2
        self.pi.publish(imu)
        if k >= self.n:
            self.finished = True

    def save(self):
        np.savez(self.timing_file, wake_ns=self.wake, latency_ns=self.lat, dt_ns=10**6,
                 steps=self.k, missed_steps=self.missed, overrun_steps=0,
                 published=int((self.wake > 0).sum()))


class NaiveController(Node):
    def __init__(self) -> None:
        super().__init__("lqr_controller")
        self.K = make_controller("lqr").K
        self.pub = self.create_publisher(Vector3Stamped, TOPICS.command, qos_profile(CONTROL_PUB))
        self.create_subscription(JointState, TOPICS.state, self.on_state, qos_profile(CONTROL_SUB))
        self.x = np.zeros(7)

    def on_state(self, msg):
        p, v, e = msg.position, msg.velocity, msg.effort
        self.x[:] = (p[0], v[0], p[1], v[1], p[2], v[2], e[0])
        cmd = Vector3Stamped()
        cmd.header.stamp = msg.header.stamp
        cmd.vector.z = feedback_command(self.K, self.x)
        self.pub.publish(cmd)


def main() -> int:
    role = sys.argv[1]
    rclpy.init(args=sys.argv)
    node = NaiveSim(float(sys.argv[2]), sys.argv[3]) if role == "sim" else NaiveController()
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        while rclpy.ok() and not getattr(node, "finished", False):
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # stopped by the bench's time limit: rclpy's SIGINT handler shut the context down
        # between two spins, and the next one cannot create its timer (RCLError)
        if rclpy.ok():
            raise
    finally:
        if role == "sim":
            try:
                if rclpy.ok():
                    time.sleep(0.05)
                    ex.spin_once(timeout_sec=0.01)    # the answers still on their way
            except Exception:
                if rclpy.ok():                        # not a SIGINT's shutdown: a fault
                    raise
            finally:
                node.save()                           # the record of the steps it took
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

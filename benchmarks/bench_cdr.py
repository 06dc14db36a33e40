"""Benchmark of the 1 kHz path's message handling: rclpy message objects against the raw CDR
that the plant and the controller use (seat_common/cdrtemplate.py, seat_common/cdr.py).

Run:  .venv/bin/python benchmarks/bench_cdr.py [--n 5000] [--domain-id 91]

In one process, on an isolated domain (localhost only), with one reliable subscriber per
topic in the same participant: per step, the plant's five publishes (object vs raw), the
state read (rclpy deserialisation vs JointStateReader), a 100-point road chunk read (rclpy vs
RoadChunkReader) and one raw ``take_message``. Prints p50 / p99 in microseconds and the
ratio raw / object, both measured in this run. For information only; no test asserts on it.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _pcts(ts: list[float]) -> tuple[float, float]:
    a = np.asarray(ts) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000, help="steps per case [5000]")
    ap.add_argument("--domain-id", type=int, default=91)
    a = ap.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(a.domain_id)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from geometry_msgs.msg import Vector3Stamped, WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu, JointState
    from trajectory_msgs.msg import JointTrajectory

    from road_profile.nodes.road_node import ChunkEncoder
    from seat_common.cdr import JointStateReader, RoadChunkReader
    from seat_common.interfaces import STATE_JOINTS
    from seat_common.messages import (imu_message, imu_template, state_template, tyre_template,
                                      vector_template)

    rclpy.init()
    node = rclpy.create_node("bench_cdr")
    q = QoSProfile(depth=100)
    q.reliability = ReliabilityPolicy.RELIABLE
    types = [("imu", Imu), ("floor", Imu), ("tyre", WrenchStamped), ("state", JointState),
             ("applied", Vector3Stamped)]
    pubs = {n: node.create_publisher(t, f"/bench_cdr/{n}", q) for n, t in types}
    subs = [node.create_subscription(t, f"/bench_cdr/{n}", lambda _m: None, q, raw=True)
            for n, t in types]
    time.sleep(1.0)                        # discovery within the participant

    imu, floor = imu_message("seat_link", 0.0), imu_message("bus_body", 0.0)
    tyre, applied = WrenchStamped(), Vector3Stamped()
    st = JointState(name=list(STATE_JOINTS))
    tpl = {"imu": imu_template("seat_link", 0.0), "floor": imu_template("bus_body", 0.0),
           "tyre": tyre_template(), "state": state_template("seat_link"),
           "applied": vector_template("seat_link")}

    def drain():
        for s in subs:
            with s.handle:
                while s.handle.take_message(s.msg_type, True) is not None:
                    pass

    def step_objects(k):
        for m in (imu, floor, tyre, st, applied):
            m.header.stamp.sec, m.header.stamp.nanosec = k, k
        imu.linear_acceleration.z = floor.linear_acceleration.z = 0.1 * k
        tyre.wrench.force.z = 1.0 * k
        st.position, st.velocity, st.effort = [0.1, 0.2, 0.3], [0.1, 0.2, 0.3], [1.0, 0.0, 2.0]
        applied.vector.z = 0.5
        pubs["imu"].publish(imu)
        pubs["floor"].publish(floor)
        pubs["tyre"].publish(tyre)
        pubs["state"].publish(st)
        pubs["applied"].publish(applied)

    def step_raw(k):
        pubs["imu"].publish(tpl["imu"].encode(k, k, 0.1 * k))
        pubs["floor"].publish(tpl["floor"].encode(k, k, 0.1 * k))
        pubs["tyre"].publish(tpl["tyre"].encode(k, k, 1.0 * k))
        pubs["state"].publish(tpl["state"].encode(k, k, 0.1, 0.2, 0.3, 0.1, 0.2, 0.3, 1.0,
                                                  0.0, 2.0))
        pubs["applied"].publish(tpl["applied"].encode(k, k, 0.0, 0.0, 0.5))

    res = {}
    for name, fn in (("five publishes, objects", step_objects), ("five publishes, raw CDR",
                                                                 step_raw)):
        ts = []
        for k in range(a.n):
            t = time.perf_counter()
            fn(k)
            ts.append(time.perf_counter() - t)
            if k % 50 == 0:
                drain()
        res[name] = _pcts(ts)
    state = tpl["state"].encode(1, 2, *([0.5] * 9))
    reader = JointStateReader()
    for name, fn in (("state read, rclpy", lambda: deserialize_message(state, JointState)),
                     ("state read, JointStateReader", lambda: reader.read(state))):
        ts = []
        for _ in range(a.n):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        res[name] = _pcts(ts)
    chunk = ChunkEncoder(1_000_000).encode(np.zeros(100), 0, 100)[0]
    road = RoadChunkReader()
    for name, fn in (("road chunk (100 pts), rclpy",
                      lambda: deserialize_message(chunk, JointTrajectory)),
                     ("road chunk (100 pts), RoadChunkReader", lambda: road.read(chunk))):
        ts = []
        for _ in range(max(a.n // 10, 50)):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        res[name] = _pcts(ts)
    # one raw take (what the recorder and the monitor pay per message)
    sub, pub = subs[0], pubs["imu"]
    ts = []
    for k in range(a.n // 100):
        for _ in range(100):
            pub.publish(tpl["imu"].encode(k, 0, 1.0))
        time.sleep(0.02)
        with sub.handle:
            while True:
                t = time.perf_counter()
                r = sub.handle.take_message(sub.msg_type, True)
                ts.append(time.perf_counter() - t)
                if r is None:
                    break
    res["one raw take_message"] = _pcts(ts)
    node.destroy_node()
    rclpy.try_shutdown()

    print(f"bench_cdr: {a.n} steps per case; microseconds")
    print(f"  {'case':40s} {'p50':>8s} {'p99':>8s}")
    for name, (p50, p99) in res.items():
        print(f"  {name:40s} {p50:8.1f} {p99:8.1f}")
    for base, new in (("five publishes, objects", "five publishes, raw CDR"),
                      ("state read, rclpy", "state read, JointStateReader"),
                      ("road chunk (100 pts), rclpy", "road chunk (100 pts), RoadChunkReader")):
        print(f"  ratio {new} / {base.split(',')[1].strip()}: "
              f"{res[new][0] / res[base][0]:.2f} (p50)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark of MCAP recording: the recorder node fed by a real publisher process, the
BagWriter alone, and reading/decoding bags back.

Run:  .venv/bin/python benchmarks/bench_bag.py [--levels 3000,6000,12000,24000] [--seconds 3]

1. Recorder: for each total rate (messages/s over 3 topics: Imu, Vector3Stamped, JointState),
   a fresh recorder process and a publisher process (1 kHz tick, rate/1000 messages per topic
   per tick, reliable or best-effort QoS); prints what the publisher achieved, what the bag
   holds, drops (published - recorded) and delivery latency (log_time - publish_time)
   p50/p99/max. The sustained throughput is the highest level with no drop.
2. Writer: BagWriter.write of real serialized Imu messages, with fsync per chunk.
3. Reader: raw iteration (BagReader), decoding (mcap_ros2, pure python) and rosbags.

The goal is >= 20x the graph's real message rate (about 4.5 kHz in total). Timings are for
information; no test asserts on them. Runs on its own ROS domain, localhost only.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GRAPH_RATE_HZ = 4500.0

PUBLISHER = r'''
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import Imu, JointState
total_rate, seconds, reliability = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
rclpy.init()
node = rclpy.create_node("bench_publisher")
qos = QoSProfile(depth=1000, reliability=(ReliabilityPolicy.RELIABLE if reliability == "reliable"
                                          else ReliabilityPolicy.BEST_EFFORT))
pubs = [node.create_publisher(t, f"/bench/{n}", qos) for n, t in
        (("imu", Imu), ("vec", Vector3Stamped), ("joint", JointState))]
msgs = [Imu(), Vector3Stamped(), JointState(name=["seat"], position=[0.0])]
deadline = time.monotonic() + 20
while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.5)
per_tick = total_rate / 1000.0 / len(pubs)
ticks = int(seconds * 1000)
sent, t0, owed = 0, time.monotonic(), 0.0
for k in range(ticks):
    owed += per_tick
    burst = int(owed)
    owed -= burst
    for _ in range(burst):
        for p, m in zip(pubs, msgs):
            p.publish(m)
            sent += 1
    delay = t0 + (k + 1) / 1000.0 - time.monotonic()
    if delay > 0:
        time.sleep(delay)
elapsed = time.monotonic() - t0
if reliability == "reliable":
    for p in pubs:
        p.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
print(json.dumps({"sent": sent, "elapsed_s": elapsed}), flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def env() -> dict[str, str]:
    e = dict(os.environ)
    e.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
    e["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    e.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return e


def percentiles(values_us: np.ndarray) -> str:
    if values_us.size == 0:
        return "-"
    p50, p99 = np.percentile(values_us, [50, 99])
    return f"{p50:7.0f} {p99:8.0f} {values_us.max():8.0f}"


def bench_recorder(levels: list[int], seconds: float, reliability: str, work: Path) -> int:
    from seat_common.bag import BagReader

    script = work / "publisher.py"
    script.write_text(PUBLISHER)
    print(f"\n== recorder, {reliability} QoS, {seconds:.0f} s per level, 3 topics ==")
    print("  target/s  achieved/s   sent  recorded  drops  latency_us p50      p99      max")
    best = 0
    for level in levels:
        bag_dir = work / f"rec_{reliability}_{level}"
        rec = subprocess.Popen(
            [sys.executable, "-m", "seat_telemetry.nodes.recorder_node", "--ros-args",
             "-p", f"bag_dir:={bag_dir}", "-p",
             'topics:=["/bench/imu", "/bench/vec", "/bench/joint"]'],
            env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        try:
            pub = subprocess.run([sys.executable, str(script), str(level), str(seconds),
                                  reliability], env=env(), capture_output=True, text=True,
                                 timeout=seconds + 60)
            result = json.loads(pub.stdout.strip().splitlines()[-1])
            time.sleep(0.5)
        finally:
            os.killpg(rec.pid, signal.SIGINT)
            rec.communicate(timeout=60)
        reader = BagReader(bag_dir)
        lat = np.array([(m.log_time_ns - m.publish_time_ns) / 1e3 for m in reader.messages()])
        recorded = lat.size
        drops = result["sent"] - recorded
        achieved = result["sent"] / result["elapsed_s"]
        print(f"  {level:8d}  {achieved:10.0f} {result['sent']:6d}  {recorded:8d} {drops:6d}"
              f"             {percentiles(lat)}")
        if drops == 0:
            best = max(best, int(achieved))
    print(f"  sustained with no drop: {best} msg/s = {best / GRAPH_RATE_HZ:.1f}x the graph's "
          f"~{GRAPH_RATE_HZ:.0f} msg/s")
    return best


def bench_writer(work: Path, n: int) -> tuple[Path, float]:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from seat_common.bag import BagWriter

    data = serialize_message(Imu())
    print(f"\n== BagWriter.write, {n} Imu messages ({len(data)} B each) ==")
    out = None
    rate = 0.0
    for compression in (None, "zstd"):
        bag_dir = work / f"writer_{compression}"
        bag = BagWriter(bag_dir, compression=compression).open()
        t = bag.add_topic("/imu", "sensor_msgs/msg/Imu")
        t0 = time.perf_counter()
        stamp = time.time_ns()
        for i in range(n):
            bag.write(t, data, stamp + i * 1000, stamp + i * 1000)
        bag.close()
        dt = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in bag_dir.glob("*.mcap"))
        print(f"  compression={compression!s:5}: {n / dt:9.0f} msg/s "
              f"({dt * 1e6 / n:5.1f} us/msg), {size / 1e6:6.1f} MB")
        if compression is None:
            out, rate = bag_dir, n / dt
    assert out is not None
    return out, rate


def bench_reader(bag_dir: Path) -> None:
    from rosbags.highlevel import AnyReader

    from seat_common.bag import BagReader

    print(f"\n== reading {bag_dir.name} ==")
    reader = BagReader(bag_dir)
    t0 = time.perf_counter()
    n = sum(1 for _ in reader.messages())
    dt = time.perf_counter() - t0
    print(f"  BagReader raw        : {n / dt:9.0f} msg/s")
    t0 = time.perf_counter()
    m = 0
    for _msg, decoded in reader.decoded():
        m += 1
    dt = time.perf_counter() - t0
    print(f"  BagReader decoded    : {m / dt:9.0f} msg/s  ({m / dt / GRAPH_RATE_HZ:.1f}x the "
          "graph rate: seconds of drive decoded per second)")
    t0 = time.perf_counter()
    k = 0
    with AnyReader([bag_dir]) as ar:
        for conn, _, raw in ar.messages():
            ar.deserialize(raw, conn.msgtype)
            k += 1
    dt = time.perf_counter() - t0
    print(f"  rosbags deserialized : {k / dt:9.0f} msg/s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="3000,6000,12000,24000,48000",
                    help="total publish rates to try [msg/s]")
    ap.add_argument("--seconds", type=float, default=3.0, help="publishing time per level [s]")
    ap.add_argument("--qos", default="reliable,best_effort")
    ap.add_argument("--writer-messages", type=int, default=200_000)
    ap.add_argument("--skip-recorder", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_bag_") as tmp:
        work = Path(tmp)
        bag_dir, write_rate = bench_writer(work, args.writer_messages)
        print(f"  writer alone: {write_rate / GRAPH_RATE_HZ:.0f}x the graph rate")
        bench_reader(bag_dir)
        if not args.skip_recorder:
            levels = [int(x) for x in args.levels.split(",")]
            for reliability in args.qos.split(","):
                bench_recorder(levels, args.seconds, reliability, work)
    return 0


if __name__ == "__main__":
    sys.exit(main())

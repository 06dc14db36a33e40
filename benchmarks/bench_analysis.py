"""Benchmark: bag -> ISO 2631 metrics throughput, fast numpy path vs plain rclpy.

Writes a rosbag2 MCAP bag with the project's BagWriter from real
``rclpy.serialization.serialize_message`` sensor_msgs/Imu messages (1 kHz stamps, a random
seat acceleration), then measures, in the same run:

* fast: ``seat_analysis.fastbag.read_topics`` (MCAP indexes + numpy over the CDR bytes)
  + ``seat_control.comfort.evaluate``;
* baseline: ``BagReader.messages`` + ``rclpy.serialization.deserialize_message`` per message
  + the same ``evaluate`` (on the first ``--baseline-samples`` messages, the rate extrapolates);
* graph: a bag holding /seat/imu, /seat/state, /seat/actuator_cmd and /bus/tyre_force at the
  same rate, through ``load_run`` (every role decoded) + metrics, fast and rclpy.

Prints samples/s for each (best of ``--repeat``). Goal: >= 1e6 accelerometer samples/s fast.

    .venv/bin/python benchmarks/bench_analysis.py [--samples 1000000] [--graph-samples 200000]
"""
from __future__ import annotations

import argparse
import sys
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _write_bag(bag_dir: Path, n: int, graph: bool, compression: str | None) -> None:
    from geometry_msgs.msg import Vector3Stamped, WrenchStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, JointState

    from seat_common.bag import BagWriter
    rng = np.random.default_rng(1)
    acc = 9.80665 + rng.normal(0.0, 0.5, n)
    t0 = 1_700_000_000_000_000_000
    imu = Imu()
    imu.header.frame_id = "seat_link"
    imu.orientation_covariance[0] = -1.0
    imu.angular_velocity_covariance[0] = -1.0
    st = JointState()
    st.name = ["seat", "body", "wheel"]
    cmd = Vector3Stamped()
    cmd.header.frame_id = "seat_link"
    ty = WrenchStamped()
    ty.header.frame_id = "bus_body"
    with BagWriter(bag_dir, fsync=False, compression=compression) as w:
        ti = w.add_topic("/seat/imu", "sensor_msgs/msg/Imu")
        if graph:
            ts = w.add_topic("/seat/state", "sensor_msgs/msg/JointState")
            tc = w.add_topic("/seat/actuator_cmd", "geometry_msgs/msg/Vector3Stamped")
            tt = w.add_topic("/bus/tyre_force", "geometry_msgs/msg/WrenchStamped")
        for k in range(n):
            ns = t0 + k * 1_000_000
            sec, nsec = divmod(ns, 1_000_000_000)
            for m in (imu, st, cmd, ty) if graph else (imu,):
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            imu.linear_acceleration.z = float(acc[k])
            w.write(ti, serialize_message(imu), ns + 50_000, ns + 20_000)
            if graph:
                a = float(acc[k] - 9.80665)
                st.position = [a * 1e-3, a * 2e-3, a * 3e-4]
                st.velocity = [a * 1e-2, a * 2e-2, a * 3e-3]
                st.effort = [a * 10.0, 0.0, a * 100.0]
                w.write(ts, serialize_message(st), ns + 60_000, ns + 20_000)
                cmd.vector.z = a * 0.1
                w.write(tc, serialize_message(cmd), ns + 400_000, ns + 350_000)
                ty.wrench.force.z = a * 100.0
                w.write(tt, serialize_message(ty), ns + 70_000, ns + 20_000)


def _fast_imu(bag: Path) -> tuple[int, float]:
    from seat_control.comfort import evaluate

    from seat_analysis.fastbag import read_topics
    d = read_topics(bag, {"/seat/imu": "sensor_msgs/msg/Imu"})["/seat/imu"]
    m = evaluate(d.columns["az"] - 9.80665, 1000.0)
    return d.count, m.aw_rms


def _rclpy_imu(bag: Path, limit: int) -> tuple[int, float]:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu

    from seat_control.comfort import evaluate
    from seat_common.bag import BagReader
    acc = []
    for i, m in enumerate(BagReader(bag).messages(["/seat/imu"])):
        if i >= limit:
            break
        acc.append(deserialize_message(m.data, Imu).linear_acceleration.z)
    a = np.array(acc)
    return a.size, evaluate(a - 9.80665, 1000.0).aw_rms


def _graph(bag: Path, fast: bool, limit: int | None = None) -> tuple[int, float]:
    from seat_analysis.extract import load_run
    from seat_analysis.metrics import comfort_result
    if fast:
        d = load_run(bag)
    else:               # the tests' reference decoder: rclpy per message
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from rclpy_reference import load_run_rclpy
        d = load_run_rclpy(bag)
    return d.accel.size, comfort_result(d).metrics.aw_rms


def _best(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000, help="IMU samples [1e6]")
    ap.add_argument("--graph-samples", type=int, default=100_000,
                    help="samples per topic of the 4-topic graph bag [1e5]; 0 = skip")
    ap.add_argument("--baseline-samples", type=int, default=100_000,
                    help="messages the plain-rclpy baseline decodes [1e5]")
    ap.add_argument("--repeat", type=int, default=3, help="best of N [3]")
    ap.add_argument("--compression", choices=["zstd", "lz4"], default=None)
    ap.add_argument("--keep", default=None, help="write the bags here and keep them")
    args = ap.parse_args()
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_analysis_"))
    try:
        imu_bag = root / "imu"
        t = time.perf_counter()
        _write_bag(imu_bag, args.samples, False, args.compression)
        size = sum(f.stat().st_size for f in imu_bag.glob("*.mcap"))
        print(f"wrote {args.samples} Imu messages ({size / 1e6:.1f} MB, compression "
              f"{args.compression or 'none'}) in {time.perf_counter() - t:.1f} s")
        t_fast, (n_fast, aw_fast) = _best(lambda: _fast_imu(imu_bag), args.repeat)
        nb = min(args.baseline_samples, args.samples)
        t_rcl, (n_rcl, aw_rcl) = _best(lambda: _rclpy_imu(imu_bag, nb), 1)
        print(f"{'IMU bag -> metrics':<34}{'samples':>10}{'time s':>9}{'samples/s':>13}")
        print(f"{'  fast (numpy CDR)':<34}{n_fast:>10}{t_fast:>9.3f}{n_fast / t_fast:>13,.0f}")
        print(f"{'  plain rclpy deserialize':<34}{n_rcl:>10}{t_rcl:>9.3f}{n_rcl / t_rcl:>13,.0f}")
        print(f"  speed-up {n_fast / t_fast / (n_rcl / t_rcl):.0f}x; a_w RMS fast {aw_fast:.6f}"
              f" m/s^2 ({n_fast} samples), rclpy {aw_rcl:.6f} m/s^2 ({n_rcl} samples)")
        print(f"  goal >= 1,000,000 samples/s: {'met' if n_fast / t_fast >= 1e6 else 'NOT met'}")
        if args.graph_samples:
            g_bag = root / "graph"
            _write_bag(g_bag, args.graph_samples, True, args.compression)
            size = sum(f.stat().st_size for f in g_bag.glob("*.mcap"))
            tg, (ng, awg) = _best(lambda: _graph(g_bag, True), args.repeat)
            tr, (nr, awr) = _best(lambda: _graph(g_bag, False), 1)
            print(f"{'graph bag (4 topics) -> load_run':<34}{'samples':>10}{'time s':>9}"
                  f"{'samples/s':>13}   ({size / 1e6:.1f} MB)")
            print(f"{'  fast':<34}{ng:>10}{tg:>9.3f}{ng / tg:>13,.0f}")
            print(f"{'  plain rclpy':<34}{nr:>10}{tr:>9.3f}{nr / tr:>13,.0f}")
            print(f"  speed-up {tr / tg:.0f}x; a_w RMS equal: {awg == awr}")
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

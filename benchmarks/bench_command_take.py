"""Cost of taking one command with its publisher's GID (seat_common.gid_take: ctypes
``rcl_take_serialized_message`` + the CDR reader + the pin's check) against the plain take
the plant used before (rclpy ``take_message`` into a Vector3Stamped, then its fields).

Run:  flock /work/bench.lock .venv/bin/python benchmarks/bench_command_take.py [--n 20000]

One process, real rclpy and Fast DDS: a publisher sends batches of 500 commands to two
reliable keep-last-1000 readers (one per case, on the same topic); once a batch has
arrived each take is timed on its own (``time.perf_counter_ns``), until ``--n`` takes per
case; p50 / p99 in microseconds. "take only" is the take call; "command" adds what the
plant does before offering the command (the fields; for the GID path the CDR reader and
the pin's comparison). Writes benchmarks/results/command_take.{json,md} through
seat_common.results. For information only; no test asserts on it.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

BATCH = 500


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="takes per case [20000]")
    a = ap.parse_args()
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from seat_common.cdr import read_vector3_stamped
    from seat_common.gid_take import GidSubscription, command_publishers
    from seat_common.polling import PolledSubscription
    from seat_common.publisher_pin import PublisherPin
    from seat_common.results import write_results

    rclpy.init()
    node = rclpy.create_node("bench_command_take")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
    plain = PolledSubscription(node, Vector3Stamped, "bench/cmd", qos)
    gid = GidSubscription(node, Vector3Stamped, "bench/cmd", qos)
    pub = node.create_publisher(Vector3Stamped, "bench/cmd", qos)
    while pub.get_subscription_count() < 2:
        time.sleep(0.01)
    time.sleep(0.5)
    pin = PublisherPin()
    pin.observe(command_publishers(node, "bench/cmd"))
    msg = Vector3Stamped()
    msg.header.frame_id = "seat_link"
    msg.vector.z = 0.25

    def plain_cmd():
        r = plain.take()
        m = r[0]
        s = m.header.stamp
        return (m.vector.x, m.header.frame_id, s.sec * 1_000_000_000 + s.nanosec, m.vector.z,
                r[1]["received_timestamp"])

    def gid_cmd():
        r = gid.take()
        if not pin.admit(r[2]):
            raise SystemExit("the benchmark's own publisher was not admitted")
        sec, nsec, frame, notice, _y, u = read_vector3_stamped(r[0])
        return notice, frame, sec * 1_000_000_000 + nsec, u, r[1]

    cases = {"plain: take only": plain.take, "GID: take only": gid.take,
             "plain: command": plain_cmd, "GID: command": gid_cmd}
    times = {c: [] for c in cases}
    clock = time.perf_counter_ns
    k = 0
    while min(len(t) for t in times.values()) < a.n:
        for _ in range(BATCH):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000,
                                                                    1_000_000_000)
            pub.publish(msg)
            k += 1
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
        time.sleep(0.05)
        # the two readers hold the same batch: alternate the cases over batches
        which = (k // BATCH) % 2
        plain_case, gid_case = (("plain: take only", "GID: take only") if which == 0
                                else ("plain: command", "GID: command"))
        for case in (plain_case, gid_case):
            fn, ts = cases[case], times[case]
            for _ in range(BATCH):
                t0 = clock()
                r = fn()
                ts.append(clock() - t0)
                if r is None:
                    raise SystemExit(f"{case}: a sample of the batch was missing")
    rows, figures = [], {"n": a.n, "batch": BATCH}
    for case, ts in times.items():
        v = np.asarray(ts[:a.n], dtype=float) / 1e3
        p50, p99 = float(np.percentile(v, 50)), float(np.percentile(v, 99))
        rows.append({"case": case, "p50 [us]": p50, "p99 [us]": p99})
        figures[case] = {"p50_us": p50, "p99_us": p99}
        print(f"{case:20s} p50 {p50:7.2f} us  p99 {p99:7.2f} us", flush=True)
    for what in ("take only", "command"):
        figures[f"extra {what} p50_us"] = (figures[f"GID: {what}"]["p50_us"]
                                           - figures[f"plain: {what}"]["p50_us"])
    write_results("command_take", figures, rows,
                  title="The plant's command take: with the publisher's GID vs plain",
                  notes="Each take timed on its own, one process, samples already delivered "
                        "(a batch of 500 per reader). 'command' is the take plus what the "
                        "plant reads before offering the command: the fields of the message "
                        "(plain) or the CDR reader and the pin's GID comparison (GID).")
    gid.destroy()
    plain.destroy()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A stranger on the graph's domain who forges the controller's commands (real rclpy, real
DDS): a separate process, no access to the graph's processes.

    python tests/stranger.py --log stranger.json [--frame seat_link] [--u 0.99]

It waits for the plant's first /seat/state (so the plant has pinned its controller), then
answers every state it receives with a command of the right frame and the state's stamp,
u = ``--u``: what the controller would send, with another value. Its publisher is reliable,
so it matches the plant's command reader in lockstep and in real time. On SIGINT/SIGTERM it
writes ``--log`` (JSON): ``sent`` (every command), ``sent_matched`` (those sent while the
plant's reader was matched: at least 1 command reader), ``states``, ``first_sent_ns``,
``last_sent_ns`` (system clock) and the endpoint GID of its publisher (``gid``, hex).
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", required=True)
    ap.add_argument("--frame", default="seat_link")
    ap.add_argument("--u", type=float, default=0.99)
    ap.add_argument("--seconds", type=float, default=600.0, help="give up after this long")
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState

    node = rclpy.create_node("stranger")
    got = dict(sent=0, sent_matched=0, states=0, first_sent_ns=0, last_sent_ns=0, gid="")
    states: list = []
    node.create_subscription(JointState, "seat/state", states.append,
                             QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                        reliability=ReliabilityPolicy.BEST_EFFORT))
    pub = None
    cmd = Vector3Stamped()
    cmd.header.frame_id = args.frame
    cmd.vector.z = args.u
    print("stranger ready", flush=True)
    t0 = time.monotonic()
    while not stop.is_set() and time.monotonic() - t0 < args.seconds:
        rclpy.spin_once(node, timeout_sec=0.01)
        if states and pub is None:       # the drive runs: now the forger joins
            pub = node.create_publisher(Vector3Stamped, "seat/actuator_cmd",
                                        QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                                   reliability=ReliabilityPolicy.RELIABLE))
            print("stranger publishing", flush=True)
        got["states"] += len(states)
        for st in states:
            cmd.header.stamp = st.header.stamp
            pub.publish(cmd)
            now = time.time_ns()
            got["sent"] += 1
            got["first_sent_ns"] = got["first_sent_ns"] or now
            got["last_sent_ns"] = now
            if pub.get_subscription_count() >= 1:
                got["sent_matched"] += 1
        states.clear()
    if pub is not None:
        mine = [i for i in node.get_publishers_info_by_topic(pub.topic_name)
                if i.node_name == "stranger"]
        got["gid"] = bytes(mine[0].endpoint_gid).hex() if mine else ""
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
    with open(args.log, "w", encoding="utf-8") as f:
        json.dump(got, f)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

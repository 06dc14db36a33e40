"""``seatstack top``: attach to a running graph and show its status, node by node.

A plain rclpy client of ``/diagnostics`` (seatstack.live.monitor): it works on a graph
started by ``seatstack run`` in another terminal, by ``ros2 launch``, or by hand, on the
domain of ``ROS_DOMAIN_ID`` (or ``--domain-id``), with the discovery settings of ``seatstack
run`` (localhost only, unless ``--network``).
"""
from __future__ import annotations

import json
import sys
import time

from seatstack.errors import SeatstackError

__all__ = ["add_parser", "run"]


def add_parser(p) -> None:
    p.add_argument("--namespace", default="",
                   help="only the nodes under this namespace (e.g. /bench1) [all]")
    p.add_argument("--once", action="store_true",
                   help="listen until every node heard has published twice (its rates are "
                        "known) or --timeout, print once, exit")
    p.add_argument("--json", action="store_true", help="with --once: one JSON object")
    p.add_argument("--timeout", type=float, default=6.0,
                   help="with --once: longest wait [s] [6]")
    p.add_argument("--network", action="store_true",
                   help="discovery beyond localhost (a graph started with --network or by "
                        "ros2 launch without localhost-only discovery)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the graph")


def run(args) -> int:
    import math
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise SeatstackError(f"--timeout must be a number of seconds > 0, got {args.timeout!r}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise SeatstackError(f"--domain-id must be 0..232, got {args.domain_id}")
    if args.json and not args.once:
        raise SeatstackError("--json needs --once (the live view is for a terminal)")
    from seatstack.launch.processes import graph_env
    from seatstack.live.monitor import DiagnosticsListener, StatusDisplay
    from seatstack.live.status import GraphStatus, plain_line, render
    env = graph_env(args.network, args.domain_id)
    listener = DiagnosticsListener(GraphStatus(namespace=args.namespace), env).start()
    try:
        if not args.once:
            display = StatusDisplay(listener, sys.stdout, per_node=True, plain_period_s=2.0)
            display.start()
            try:
                while True:
                    time.sleep(0.5)
            finally:
                display.stop()
        snap = _settle(listener, args.timeout)
    finally:
        listener.stop()
    if not snap["nodes"]:
        raise SeatstackError(
            f"no /diagnostics from any node{' under ' + args.namespace if args.namespace else ''}"
            f" within {args.timeout:g} s on ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID', '0')}: is "
            "a graph running there (--domain-id, --namespace, --network)?")
    if args.json:
        print(json.dumps(snap, indent=1))
    else:
        from rich.console import Console
        Console().print(render(snap, per_node=True))
        print(plain_line(snap))
    return 0


def _settle(listener, timeout_s: float) -> dict:
    """Listen until every node heard has two statuses and no new node appeared for 1.5 s
    (more than a diagnostics period), at least 2.5 s; at most ``timeout_s``."""
    t0 = time.monotonic()
    seen, since = 0, t0
    while True:
        snap = listener.snapshot()
        now = time.monotonic()
        nodes = snap["nodes"].values()
        if len(nodes) != seen:
            seen, since = len(nodes), now
        if now - t0 >= timeout_s or (now - t0 >= 2.5 and nodes and now - since >= 1.5
                                     and all(n["prev_stamp_s"] is not None for n in nodes)):
            return snap
        time.sleep(0.1)

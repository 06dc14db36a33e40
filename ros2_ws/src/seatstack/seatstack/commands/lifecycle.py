"""``seatstack lifecycle NODE [get|configure|activate|deactivate|cleanup|shutdown]``: a client
of the standard lifecycle services of one managed node (lifecycle_msgs ``get_state`` and
``change_state``), so it works on any ROS 2 lifecycle node, as ``ros2 lifecycle`` does on a
full install. ``get`` (the default) prints the node's state; a transition prints the state
it reached, or fails with the node's refusal."""
from __future__ import annotations

import argparse

__all__ = ["add_parser", "run", "TRANSITIONS"]

#: transition name -> lifecycle_msgs/msg/Transition id (shutdown: chosen from the state)
TRANSITIONS = {"configure": 1, "cleanup": 2, "activate": 3, "deactivate": 4}
#: primary state id -> the shutdown transition that leaves it
_SHUTDOWN_FROM = {1: 5, 2: 6, 3: 7}        # unconfigured, inactive, active
#: the standard state machine (design.ros2.org "Managed nodes"): transition -> from state
_FROM = {"configure": "unconfigured", "cleanup": "inactive", "activate": "inactive",
         "deactivate": "active"}


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("node", metavar="NODE", help="node name, e.g. seat_sim or lqr_controller")
    p.add_argument("action", nargs="?", default="get",
                   choices=("get", *TRANSITIONS, "shutdown"),
                   help="print the state (default) or trigger this transition")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wait this long for the node's services [10 s]")


def _state(node, name: str, timeout_s: float):
    from lifecycle_msgs.srv import GetState

    from seatstack.commands._graph_client import call
    return call(node, GetState, f"{name}/get_state", GetState.Request(), timeout_s).current_state


def run(args: argparse.Namespace) -> int:
    from seatstack.commands._graph_client import GraphError, change_state, client, node_name

    name = node_name(args.node)
    if not args.timeout > 0:
        raise GraphError(f"--timeout must be > 0 s, got {args.timeout!r}")
    with client() as node:
        before = _state(node, name, args.timeout)
        if args.action == "get":
            print(f"{name}: {before.label}")
            return 0
        if args.action == "shutdown":
            tid = _SHUTDOWN_FROM.get(before.id)
            if tid is None:
                raise GraphError(f"{name} is {before.label}: it cannot shut down from there")
        else:
            tid = TRANSITIONS[args.action]
            want = _FROM[args.action]
            if before.label != want:
                raise GraphError(f"{name} is {before.label}: {args.action} starts from "
                                 f"{want}")
        ok, _before, after = change_state(node, name, tid, args.timeout)
        if not ok:
            raise GraphError(f"{name} refused {args.action} in state {before.label}; it is "
                             f"{after} (see its log for the reason)")
        print(f"{name}: {before.label} -> {after}")
    return 0

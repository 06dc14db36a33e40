"""``seatstack lifecycle NODE [get|configure|activate|deactivate|cleanup|shutdown]``: a
client of the standard lifecycle_msgs services of one managed node (``<node>/get_state``,
``<node>/change_state``). The plant (seat_sim) and the controller (lqr_controller) are
managed nodes; started with ``-p autostart:=false`` they wait, unconfigured, for this."""
from __future__ import annotations

import argparse

__all__ = ["add_parser", "run", "ACTIONS"]

ACTIONS = ("get", "configure", "activate", "deactivate", "cleanup", "shutdown")


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("node", metavar="NODE", help="node name, e.g. seat_sim or /bench1/seat_sim")
    p.add_argument("action", nargs="?", default="get", choices=ACTIONS,
                   help="get the state (default) or request a transition")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wait this long for the node's services [10 s]")


def run(args: argparse.Namespace) -> int:
    from ._graph_client import GraphError, call, client, node_name

    name = node_name(args.node)
    if not args.timeout > 0:
        raise GraphError(f"--timeout must be > 0 s, got {args.timeout!r}")
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    with client() as node:
        if args.action != "get":
            req = ChangeState.Request(transition=Transition(label=args.action))
            resp = call(node, ChangeState, f"{name}/change_state", req, args.timeout)
            state = call(node, GetState, f"{name}/get_state", GetState.Request(),
                         args.timeout).current_state.label
            if not resp.success:
                raise GraphError(f"{name} refused {args.action} in state {state} (its log "
                                 "says why)")
            print(f"{name}: {args.action}: now {state}")
            return 0
        state = call(node, GetState, f"{name}/get_state", GetState.Request(), args.timeout)
        print(f"{name}: {state.current_state.label}")
    return 0

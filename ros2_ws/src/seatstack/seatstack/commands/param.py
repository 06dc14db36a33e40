"""``seatstack param get|set|list NODE [NAME [VALUE]]``: a client of the standard parameter
services of one node (rcl_interfaces ``get_parameters``, ``set_parameters``,
``list_parameters``). VALUE is YAML, as ``ros2 param set`` reads it (``0.02``, ``true``,
``[1.0, 2.0]``). A parameter that cannot change at run time is read-only: the node refuses
it and says so."""
from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=("get", "set", "list"))
    p.add_argument("node", metavar="NODE", help="node name, e.g. lqr_controller")
    p.add_argument("name", nargs="?", metavar="NAME", help="parameter name (get, set)")
    p.add_argument("value", nargs="?", metavar="VALUE", help="new value, as YAML (set)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wait this long for the node's services [10 s]")


def _value(text: str):
    """YAML text -> a Python value rclpy can send (ints in a float list become floats)."""
    import yaml

    from seatstack.commands._graph_client import GraphError
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise GraphError(f"VALUE {text!r} is not YAML: {str(exc).splitlines()[0]}") from None
    if isinstance(v, list) and any(isinstance(x, float) for x in v):
        v = [float(x) if isinstance(x, int) and not isinstance(x, bool) else x for x in v]
    if v is None or isinstance(v, dict):
        raise GraphError(f"VALUE {text!r} must be a number, a string, true/false or a list")
    return v


def run(args: argparse.Namespace) -> int:
    from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
    from rclpy.parameter import Parameter, parameter_value_to_python

    from seatstack.commands._graph_client import GraphError, call, client, node_name

    name = node_name(args.node)
    if args.action in ("get", "set") and not args.name:
        raise GraphError(f"param {args.action} needs NAME")
    if args.action == "set" and args.value is None:
        raise GraphError("param set needs VALUE")
    if not args.timeout > 0:
        raise GraphError(f"--timeout must be > 0 s, got {args.timeout!r}")
    with client() as node:
        if args.action == "list":
            resp = call(node, ListParameters, f"{name}/list_parameters",
                        ListParameters.Request(), args.timeout)
            for n in sorted(resp.result.names):
                print(n)
            return 0
        if args.action == "get":
            resp = call(node, GetParameters, f"{name}/get_parameters",
                        GetParameters.Request(names=[args.name]), args.timeout)
            value = parameter_value_to_python(resp.values[0]) if resp.values else None
            if value is None:
                raise GraphError(f"{name} has no parameter {args.name!r} (seatstack param "
                                 f"list {args.node})")
            print(f"{name} {args.name} = {value!r}")
            return 0
        value = _value(args.value)
        if value == []:
            # an empty YAML list has no element type: take the parameter's own (K = [])
            resp = call(node, GetParameters, f"{name}/get_parameters",
                        GetParameters.Request(names=[args.name]), args.timeout)
            kind = resp.values[0].type if resp.values else 0
            p = Parameter(args.name, Parameter.Type(kind) if kind else None,
                          value).to_parameter_msg()
        else:
            p = Parameter(args.name, value=value).to_parameter_msg()
        resp = call(node, SetParameters, f"{name}/set_parameters",
                    SetParameters.Request(parameters=[p]), args.timeout)
        r = resp.results[0]
        if not r.successful:
            raise GraphError(f"{name} refused {args.name} = {args.value}: {r.reason}")
        print(f"{name} {args.name} = {args.value}: set")
    return 0

"""A short-lived rclpy client of a running graph, for ``seatstack lifecycle`` and
``seatstack param``: it calls the standard ROS 2 services of one node (lifecycle_msgs,
rcl_interfaces), so it works on any ROS 2 node, on this pip-only machine too."""
from __future__ import annotations

import contextlib
import os
import re

from ..errors import SeatstackError

__all__ = ["GraphError", "client", "node_name", "call"]

_NAME = re.compile(r"^/?([A-Za-z_][A-Za-z0-9_]*/)*[A-Za-z_][A-Za-z0-9_]*$")


class GraphError(SeatstackError):
    """A node of the running graph cannot be reached, or refused the request."""


def node_name(text: str) -> str:
    """The fully qualified node name of ``text`` (``seat_sim`` -> ``/seat_sim``)."""
    if not _NAME.fullmatch(text):
        raise GraphError(f"NODE {text!r} is not a ROS node name (e.g. seat_sim or "
                         "/bench1/seat_sim)")
    return text if text.startswith("/") else "/" + text


@contextlib.contextmanager
def client():
    """An initialised rclpy context with one node, shut down on exit."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"seatstack_cli_{os.getpid()}")
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def call(node, srv_type, service: str, request, timeout_s: float):
    """Call ``service`` and return its response; :class:`GraphError` naming the service if
    it does not appear or answer within ``timeout_s`` [s]."""
    import rclpy
    cli = node.create_client(srv_type, service)
    try:
        if not cli.wait_for_service(timeout_sec=timeout_s):
            raise GraphError(f"no service {service} within {timeout_s:g} s: is the node "
                             "running, in this ROS_DOMAIN_ID (and namespace)?")
        future = cli.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
        if not future.done() or future.result() is None:
            raise GraphError(f"{service} did not answer within {timeout_s:g} s")
        return future.result()
    finally:
        node.destroy_client(cli)

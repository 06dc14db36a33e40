"""A short-lived rclpy client of a running graph, for ``seatstack lifecycle`` and
``seatstack param``: it calls the standard ROS 2 services of one node (lifecycle_msgs,
rcl_interfaces), so it works on any ROS 2 node, on this pip-only machine too."""
from __future__ import annotations

import contextlib
import os
import re
import time

from seatstack.errors import SeatstackError

__all__ = ["GraphError", "client", "node_name", "call", "change_state"]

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


#: One attempt of a service call [s]. A request sent just after discovery can lose its
#: response: the client sees the server before the server's response writer has matched the
#: client's reader, and DDS then delivers the response to nobody. So an unanswered request
#: is sent again (the requests here are idempotent, or checked: see ``change_state``).
ATTEMPT_S = 3.0


def call(node, srv_type, service: str, request, timeout_s: float, retry: bool = True):
    """Call ``service`` and return its response; :class:`GraphError` naming the service if
    it does not appear or answer within ``timeout_s`` [s]. With ``retry`` an unanswered
    request is sent again every ``ATTEMPT_S``; without, it is sent once."""
    import rclpy
    cli = node.create_client(srv_type, service)
    try:
        deadline = time.monotonic() + timeout_s
        if not cli.wait_for_service(timeout_sec=timeout_s):
            raise GraphError(f"no service {service} within {timeout_s:g} s: is the node "
                             "running, in this ROS_DOMAIN_ID (and namespace)?")
        while True:
            left = deadline - time.monotonic()
            future = cli.call_async(request)
            rclpy.spin_until_future_complete(
                node, future, timeout_sec=max(0.1, min(ATTEMPT_S, left) if retry else left))
            if future.done() and future.result() is not None:
                return future.result()
            cli.remove_pending_request(future)
            if not retry or time.monotonic() >= deadline:
                raise GraphError(f"{service} did not answer within {timeout_s:g} s")
    finally:
        node.destroy_client(cli)


def change_state(node, name: str, transition_id: int, timeout_s: float):
    """One lifecycle transition of node ``name``; returns ``(success, before, after)``
    labels. A request whose response was lost is not sent twice blindly: the node's state
    says whether it went through."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    def state() -> str:
        return call(node, GetState, f"{name}/get_state", GetState.Request(),
                    timeout_s).current_state.label
    before = state()
    req = ChangeState.Request(transition=Transition(id=transition_id))
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            ok = call(node, ChangeState, f"{name}/change_state", req,
                      max(0.5, min(ATTEMPT_S * 4, deadline - time.monotonic())),
                      retry=False).success
            return ok, before, state()
        except GraphError:
            now = state()
            if now != before:                # it went through; the answer was lost
                return True, before, now
            if time.monotonic() >= deadline:
                raise

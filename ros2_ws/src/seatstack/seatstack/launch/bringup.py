"""Bring the managed nodes of a launched graph up through their lifecycle transitions.

``seatstack run`` starts the plant and the controller with ``autostart: false``; once every
process runs, :func:`bring_up` configures each managed node, then activates them in order (the
controller before the plant, so that the first state already finds an active controller), and
prints each transition. It is a short-lived client of the standard lifecycle_msgs services,
on the graph's own domain and discovery settings; its context is gone before the drive starts.
"""
from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator

from seatstack.errors import LaunchError
from seatstack.launch.processes import ProcessLauncher

__all__ = ["bring_up", "MANAGED", "graph_environment"]

#: managed nodes of each plant kind, in activation order
MANAGED = {"sim": ("lqr_controller", "seat_sim"), "driver": ("lqr_controller", "seat_driver"),
           "canopen": ("lqr_controller", "seat_canopen")}

_CONFIGURE, _ACTIVATE = 1, 3


@contextlib.contextmanager
def graph_environment(env: dict[str, str]) -> Iterator[None]:
    """This process's environment as the graph's (domain, discovery, Fast DDS profile)
    while the client's context is created."""
    keys = [k for k in env if k.startswith(("ROS_", "FASTRTPS_", "FASTDDS_", "RMW_"))]
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: env[k] for k in keys})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def bring_up(launcher: ProcessLauncher, names: tuple[str, ...], timeout_s: float,
             log: Callable[[str], None] = print,
             stack: contextlib.ExitStack | None = None) -> bool:
    """Configure, then activate, the managed nodes ``names`` of ``launcher``'s graph.

    Returns False (having done nothing more) as soon as a process of the graph has failed:
    the caller reports it. Raises :class:`LaunchError` if a node does not offer its
    lifecycle services within ``timeout_s`` [s] or refuses a transition.

    ``stack``: the client (a DDS participant) is left open until the caller closes the
    stack, after the drive. Closed here, it would leave the graph in the first milliseconds
    of the drive, just after the plant's activation, and a participant leaving or joining
    the graph can cost the loop a burst of missed steps (docs/performance.md).
    """
    from lifecycle_msgs.srv import ChangeState

    from seatstack.commands._graph_client import change_state, client
    ns = launcher.namespace.rstrip("/")
    full = {n: f"{ns}/{n}" if ns else f"/{n}" for n in names}
    own = contextlib.ExitStack()
    with graph_environment(launcher.env):
        node = (stack or own).enter_context(client())
    with own:
        deadline = time.monotonic() + timeout_s
        for name in names:
            cli = node.create_client(ChangeState, f"{full[name]}/change_state")
            try:
                while not cli.wait_for_service(timeout_sec=0.5):
                    if launcher.failed():
                        return False
                    if time.monotonic() > deadline:
                        raise LaunchError(
                            f"{name} offered no lifecycle services within {timeout_s:.0f} s; "
                            f"see {launcher.log_dir / (name + '.log')}")
            finally:
                node.destroy_client(cli)
        for tid, verb in ((_CONFIGURE, "configure"), (_ACTIVATE, "activate")):
            for name in names:
                ok, before, after = change_state(node, full[name], tid, 60.0)
                if not ok:
                    if launcher.failed():
                        return False
                    why = _refusal(launcher.log_dir / (name + ".log"), verb)
                    raise LaunchError(f"{name} refused {verb} ({before} -> {after})"
                                      + (f": {why}" if why else "") + "; see "
                                      f"{launcher.log_dir / (name + '.log')}")
                log(f"lifecycle: {name} {before} -> {after}")
    return True


def _refusal(log_path, verb: str) -> str:
    """The reason the node logged for refusing ``verb`` (ManagedNode's one line), or ""."""
    import re
    try:
        text = log_path.read_text(errors="replace")
    except OSError:
        return ""
    found = re.findall(rf"lifecycle: {verb} refused in state \w+: (.*)", text)
    return found[-1].strip() if found else ""

"""The ``foxglove_bridge``'s parameters as plain values (no rclpy, no foxglove), for the node
and the launcher. :data:`BRIDGE_PARAMS` is the one specification (as the recorder's).
"""
from __future__ import annotations

from typing import Any, Mapping

from seat_common.interfaces import TOPICS
from seat_common.paramspec import RT_PARAMS, ParamSpec, ParamSpecError

__all__ = ["BRIDGE_PARAMS", "DECIMATED_TOPICS", "DEFAULT_PORT", "check_params"]

#: The Foxglove app's default WebSocket port.
DEFAULT_PORT = 8765

#: The 1 kHz topics of the graph (relative names, resolved in the bridge's namespace): the
#: ones the bridge decimates to ``max_rate_hz``. Every other topic (10 Hz comfort metrics,
#: 1 Hz /diagnostics, road chunks) is forwarded message by message.
DECIMATED_TOPICS = (TOPICS.state, TOPICS.imu, TOPICS.command, TOPICS.applied, TOPICS.tyre,
                    TOPICS.floor_imu, TOPICS.stroke, TOPICS.aw)

BRIDGE_PARAMS = (
    ParamSpec("host", "127.0.0.1", "address the WebSocket server listens on: 127.0.0.1 (this "
              "machine only, the default); 0.0.0.0 only with seatstack run --network"),
    ParamSpec("port", DEFAULT_PORT, "WebSocket port (0: any free port, printed in the log)",
              "", 0, 65535),
    ParamSpec("max_rate_hz", 100.0, "rate the 1 kHz topics (decimated_topics) are forwarded "
              "at: the newest sample every 1/max_rate_hz; 0: every message", "Hz", 0.0, 1000.0),
    ParamSpec("decimated_topics", DECIMATED_TOPICS, "topics decimated to max_rate_hz "
              "(relative names resolve in the node's namespace)"),
    ParamSpec("discovery_period_s", 0.5, "how often the graph is looked at for new topics and "
              "for subscriptions to start or stop", "s", 0.05, 10.0),
) + RT_PARAMS


def check_params(values: Mapping[str, Any], where: str = "foxglove_bridge") -> None:
    """What :data:`BRIDGE_PARAMS` cannot say: ``host`` is an IPv4 address.

    Raises
    ------
    ParamSpecError
        One line naming the parameter.
    """
    import ipaddress
    host = values.get("host", "127.0.0.1")
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        raise ParamSpecError(f"{where}: parameter host must be an IPv4 address such as "
                             f"127.0.0.1 or 0.0.0.0, got {host!r}") from None

"""All nodes of the graph in one process on one executor (``seatstack run --compose``).

For comparison with the default multi-process graph (docs/performance.md). Parameters come
from the same params file; each node reads its own section.
"""
from __future__ import annotations

import sys

from road_profile.nodes.road_node import RoadNode
from seat_control.nodes.comfort_monitor_node import ComfortMonitorNode
from seat_control.nodes.controller_node import ControllerNode
from seat_common.node import run_nodes
from seat_sim.nodes.sim_node import SimNode


def main(args=None) -> int:
    from seat_telemetry.nodes.recorder_node import RecorderNode
    return run_nodes([RecorderNode, ComfortMonitorNode, ControllerNode, RoadNode, SimNode], args)


if __name__ == "__main__":
    sys.exit(main())

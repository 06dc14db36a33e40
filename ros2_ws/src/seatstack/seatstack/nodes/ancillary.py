"""The three nodes around the 1 kHz loop in one non-real-time process (an experiment).

``python -m seatstack.nodes.ancillary --ros-args --params-file <run>/params.yaml`` runs the
recorder, the comfort monitor and the road node on one executor (``run_nodes``), in place
of their three processes; each reads its own section of the params file. Compared with
three processes it saves two executors' idle spinning and two DDS participants, and
``/seat/imu`` reaches one participant (both readers) instead of two. Measured against the
separate processes in ``benchmarks/bench_node_cpu.py --ancillary``; not what ``seatstack
run`` starts (``seatstack.launch.graph.NODES``).
"""
from __future__ import annotations

import sys

from road_profile.nodes.road_node import RoadNode
from seat_control.nodes.comfort_monitor_node import ComfortMonitorNode
from seat_common.node import run_nodes

__all__ = ["main"]


def main(args=None) -> int:
    from seat_telemetry.nodes.recorder_node import RecorderNode
    return run_nodes([RecorderNode, ComfortMonitorNode, RoadNode], args)


if __name__ == "__main__":
    sys.exit(main())

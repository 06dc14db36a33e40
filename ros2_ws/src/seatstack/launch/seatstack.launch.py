"""ros2 launch file for machines with a full ROS 2 install (launch_ros is not on PyPI).

    ros2 launch seatstack seatstack.launch.py [params_file:=FILE] [namespace:=NS]
                                              [rt:=true|false] [lockstep:=false|true]
                                              [live:=false|true]

Starts the same graph as `seatstack run`, with the same parameter file format
(share/seatstack/config/seatstack.yaml) and the same real-time profile
(seatstack.launch.graph.rt_profile: SCHED_FIFO loop threads, locked memory, the nodes around
the loop at nice +10), on by default; a node that may not use SCHED_FIFO warns in one line
and runs on. ``lockstep:=true`` runs the plant in simulated time (/clock, use_sim_time).
``live:=true`` adds the read-only Foxglove WebSocket bridge on ws://127.0.0.1:8765
(docs/live.md).
Record with `ros2 bag record -s mcap -a`, or add the recorder node below (it is included).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = [
    ("seat_telemetry", "recorder", "recorder"),
    ("seat_control", "comfort_monitor", "comfort_monitor"),
    ("seat_control", "lqr_controller", "lqr_controller"),
    ("road_profile", "road_profile_node", "road_profile"),
    ("seat_sim", "seat_sim_node", "seat_sim"),
]
BRIDGE = ("seat_telemetry", "foxglove_bridge", "foxglove_bridge")


def _nodes(context):
    from seatstack.launch.graph import rt_profile
    params = LaunchConfiguration("params_file").perform(context)
    ns = LaunchConfiguration("namespace").perform(context)
    rt = LaunchConfiguration("rt").perform(context).lower() in ("1", "true", "yes")
    lockstep = LaunchConfiguration("lockstep").perform(context).lower() in ("1", "true", "yes")
    profile = rt_profile("sim") if rt else {}
    live = LaunchConfiguration("live").perform(context).lower() in ("1", "true", "yes")
    out = []
    for pkg, exe, name in NODES + ([BRIDGE] if live else []):
        extra = dict(profile.get(name, {}))
        if lockstep:
            if name in ("seat_sim", "lqr_controller"):
                extra["lockstep"] = True
            if name != "seat_sim":
                extra["use_sim_time"] = True
        out.append(Node(package=pkg, executable=exe, name=name, namespace=ns,
                        parameters=[params, extra] if extra else [params], output="screen"))
    return out


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("seatstack"), "config",
                                  "seatstack.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params),
        DeclareLaunchArgument("namespace", default_value=""),
        DeclareLaunchArgument("rt", default_value="true",
                              description="the real-time profile (where permitted)"),
        DeclareLaunchArgument("lockstep", default_value="false",
                              description="simulated time owned by the plant"),
        DeclareLaunchArgument("live", default_value="false",
                              description="the read-only Foxglove WebSocket bridge"),
        OpaqueFunction(function=_nodes),
    ])

"""The node graph as data: which nodes, their modules, and their parameters (no rclpy).

:func:`build_params` merges a user params file with the command-line options into one ROS 2
params YAML that every node loads (``--ros-args --params-file``). A key no node declares, or
a value outside its specification, is an error before anything starts.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from road_profile.events import format_event, format_events, parse_events
from road_profile.iso8608 import road_class
from seat_common.interfaces import RECORDED_TOPICS
from seat_sim.params import BusSeatParams
from seat_common.paramspec import ParamSpec, ParamSpecError, validate_value

from seatstack.errors import LaunchError
# the recorder's specs live with the node (rclpy-free module); RECORDER_PARAMS re-exported
from seat_telemetry.nodes.recorder_params import RECORDER_PARAMS  # noqa: F401
from seat_telemetry.nodes.recorder_params import check_params as check_recorder_params
from seat_telemetry.nodes.bridge_params import check_params as check_bridge_params

#: an absolute ROS namespace: /token[/token...], tokens [A-Za-z_][A-Za-z0-9_]*
_NAMESPACE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+/?")

__all__ = ["NodeSpec", "NODES", "DRIVER_NODE", "CANOPEN_NODE", "PLANTS", "RunOptions",
           "build_params", "graph_nodes",
           "emulator_args", "load_params_file", "node_specs", "BRIDGE_NODE"]


@dataclass(frozen=True)
class NodeSpec:
    """A node of the graph: ROS name, python module to run, and where its specs live."""

    name: str
    module: str
    spec_ref: str  # "module:ATTR" of its ParamSpec tuple


NODES = (
    NodeSpec("recorder", "seat_telemetry.nodes.recorder_node",
             "seat_telemetry.nodes.recorder_params:RECORDER_PARAMS"),
    NodeSpec("comfort_monitor", "seat_control.nodes.comfort_monitor_node",
             "seat_control.nodes.comfort_monitor_node:MONITOR_PARAMS"),
    NodeSpec("lqr_controller", "seat_control.nodes.controller_node",
             "seat_control.nodes.controller_params:CONTROLLER_PARAMS"),
    NodeSpec("road_profile", "road_profile.nodes.road_node", "road_profile.nodes.road_node:ROAD_PARAMS"),
    NodeSpec("seat_sim", "seat_sim.nodes.sim_node", "seat_sim.nodes.sim_params:SIM_PARAMS"),
)

#: ``--plant driver``: the actuator driver replaces the simulator (with the hardware emulator,
#: a separate non-ROS process, behind it); the road node is not needed (the emulator
#: computes the road), controller, monitor and recorder are unchanged.
DRIVER_NODE = NodeSpec("seat_driver", "seat_hardware.nodes.driver_node",
                       "seat_hardware.nodes.driver_node:DRIVER_PARAMS")


#: ``--plant canopen``: the CiA 402 CANopen driver replaces the simulator, with the CAN hub
#: (the stand-in for the wire) and the emulated drive (non-ROS processes) behind it
#: (seatstack.launch.canopen; docs/hardware.md, "CANopen")
CANOPEN_NODE = NodeSpec("seat_canopen", "seat_canopen.nodes.canopen_driver_node",
                        "seat_canopen.nodes.canopen_params:CANOPEN_PARAMS")
#: ``--plant canopen --lockstep``: the heartbeat consumer times of host and drive [ms]
LOCKSTEP_HEARTBEAT_MS = 1000
#: the plant kinds of ``--plant`` and the node of each
PLANTS = {"sim": "seat_sim", "driver": "seat_driver", "canopen": "seat_canopen"}

#: ``--live``: the Foxglove WebSocket bridge (read-only), started before the other nodes so
#: that a viewer sees the whole drive
BRIDGE_NODE = NodeSpec("foxglove_bridge", "seat_telemetry.nodes.bridge_node",
                       "seat_telemetry.nodes.bridge_params:BRIDGE_PARAMS")

#: every node that has a section in the params file (those not started are inert)
_ALL_NODES = NODES + (DRIVER_NODE, CANOPEN_NODE, BRIDGE_NODE)


def graph_nodes(plant: str = "sim") -> tuple[NodeSpec, ...]:
    """The nodes of the graph for ``--plant sim|driver``, in start order (``--live`` starts
    :data:`BRIDGE_NODE` before them)."""
    if plant in ("driver", "canopen"):
        return tuple(n for n in NODES if n.name not in ("seat_sim", "road_profile")) + (
            DRIVER_NODE if plant == "driver" else CANOPEN_NODE,)
    return NODES


def node_specs(node: NodeSpec) -> tuple[ParamSpec, ...]:
    import importlib
    mod, attr = node.spec_ref.split(":")
    return getattr(importlib.import_module(mod), attr)


@dataclass
class RunOptions:
    """Options of ``seatstack run`` (SI / km/h as named)."""

    road: str = "B"
    speed_kmh: float = 100.0
    controller: str = "lqr"
    duration_s: float | None = None
    distance_m: float | None = None
    seed: int = 0
    bag: str | None = None
    params: str | None = None
    road_csv: str | None = None
    road_events: tuple[str, ...] = ()           # --road-event specs (road_profile.events)
    namespace: str = ""
    plant: str = "sim"                           # "sim", "driver" or "canopen" (PLANTS)
    no_state: bool = False                       # canopen: no plant state on the bus
    estimator: str | None = None                 # "none" | "kalman"; None: params file
    rt: bool = True                              # the real-time profile (rt_profile)
    lockstep: bool = False                       # simulated time owned by the plant
    live: bool = False                           # the Foxglove bridge (--live)
    live_port: int | None = None                 # its WebSocket port; None: params file/8765
    network: bool = False                        # --network: the bridge listens on 0.0.0.0
    extra: dict = field(default_factory=dict)   # {node: {param: value}} from the CLI

    def estimator_in(self, params: dict) -> str:
        """The controller's estimator in the built ``params`` ("none" or "kalman")."""
        return params["lqr_controller"]["ros__parameters"].get("estimator", "none")

    def drive_duration_s(self) -> float:
        if self.duration_s is not None:
            return float(self.duration_s)
        if self.distance_m is not None:
            return float(self.distance_m) / (self.speed_kmh / 3.6)
        return 20.0


#: nice value of the nodes around the loop in the real-time profile (they must never take a
#: core from it; they keep up with their work at any priority, their queues are deep)
ANCILLARY_NICE = 10
#: SCHED_FIFO priority of the middleware threads of the nodes that read the plant's 1 kHz
#: topics (recorder, monitor), below the loop processes' (70): Fast DDS's shared-memory
#: transport has the writer and the reader's receive thread share a port lock, so a receive
#: thread preempted by ordinary threads while it holds it stalled the plant loop's publish
#: (benchmarks/trace_misses.py; docs/performance.md, "Why the rest are missed")
ANCILLARY_MIDDLEWARE_PRIORITY = 50


def rt_profile(plant: str = "sim") -> dict[str, dict[str, object]]:
    """The real-time profile, on by default (``--no-rt`` turns it off): ``{node: {param:
    value}}``.

    The plant's loop thread (SCHED_FIFO 80) and the controller's (79) share the last CPU; the
    middleware receive threads of both processes (70) and their executor threads (60) run
    under SCHED_FIFO too, unpinned; both lock their memory as it is touched (mlockall with
    MCL_ONFAULT). The road and the comfort monitor run at nice +10; the middleware threads
    of the recorder and the monitor under SCHED_FIFO 50. Where SCHED_FIFO is not
    permitted each node warns in one line and runs with normal scheduling. Measured in
    docs/performance.md.
    """
    cpu = max((os.cpu_count() or 1) - 1, 0)
    common = dict(cpu_affinity=cpu, lock_memory=True, rt_middleware_priority=70,
                  rt_executor_priority=60)
    plant_node = PLANTS[plant]
    out: dict[str, dict[str, object]] = {plant_node: dict(rt_priority=80, **common),
                                         "lqr_controller": dict(rt_priority=79, **common),
                                         "comfort_monitor": dict(
                                             nice=ANCILLARY_NICE,
                                             rt_middleware_priority=ANCILLARY_MIDDLEWARE_PRIORITY),
                                         "recorder": dict(
                                             rt_middleware_priority=ANCILLARY_MIDDLEWARE_PRIORITY)}
    out["foxglove_bridge"] = dict(nice=ANCILLARY_NICE,
                                  rt_middleware_priority=ANCILLARY_MIDDLEWARE_PRIORITY)
    if plant == "sim":
        out["road_profile"] = dict(nice=ANCILLARY_NICE)
    return out


def _positive(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise LaunchError(f"{name} must be a finite number > 0 {unit}, got {value!r}")
    return float(value)


def load_params_file(path: str | os.PathLike) -> dict[str, dict[str, object]]:
    """Read a ROS 2 params YAML into ``{node_name_or_/**: {param: value}}``."""
    p = Path(path)
    if not p.exists():
        raise LaunchError(f"params file {str(p)!r} does not exist")
    if p.is_dir():
        raise LaunchError(f"params file {str(p)!r} is a directory")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0]
        raise LaunchError(f"params file {str(p)!r} is not valid YAML: {first}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise LaunchError(f"params file {str(p)!r}: expected a mapping of node names")
    out = {}
    for node, body in data.items():
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise LaunchError(f"params file {str(p)!r}: node {node!r} lacks 'ros__parameters'")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise LaunchError(f"params file {str(p)!r}: {node}.ros__parameters must be a mapping")
        out[str(node).lstrip("/") if node != "/**" else "/**"] = dict(params)
    return out


#: Shortest drive [s]: the comfort summary needs one running-RMS window (tau = 1 s).
MIN_DRIVE_S = 1.0


def build_params(opt: RunOptions) -> dict[str, dict]:
    """Full params YAML content for every node, validated against the node specs."""
    _positive("--speed", opt.speed_kmh, "km/h")
    if opt.duration_s is not None:
        _positive("--duration", opt.duration_s, "s")
    if opt.distance_m is not None:
        _positive("--distance", opt.distance_m, "m")
    if opt.drive_duration_s() < MIN_DRIVE_S:
        what = ("--duration" if opt.duration_s is not None else "--distance")
        raise LaunchError(f"{what} gives a {opt.drive_duration_s():.3g} s drive; a drive lasts "
                          f"at least {MIN_DRIVE_S:g} s (one running-RMS window of ISO 2631-1)")
    if not isinstance(opt.seed, int) or opt.seed < 0:
        raise LaunchError(f"--seed must be an integer >= 0, got {opt.seed!r}")
    events = parse_events(opt.road_events)   # RoadError naming the spec
    if not opt.road_csv:
        road_class(opt.road)  # RoadError naming the class
    else:
        # read it now: a bad file must stop the run before any node starts
        from road_profile.csv_road import MeasuredRoad
        MeasuredRoad.from_csv(opt.road_csv, events=events)  # RoadError naming file and line
    if opt.namespace and not _NAMESPACE.fullmatch(opt.namespace):
        raise LaunchError(f"--namespace {opt.namespace!r} is not a ROS namespace: give an "
                          "absolute name like /bench1 or /bus/seat_2 (letters, digits, _; "
                          "no part may start with a digit)")
    from seat_control.controllers import CONTROLLERS
    if opt.controller not in CONTROLLERS:
        raise LaunchError(f"--controller must be one of {', '.join(CONTROLLERS)}, "
                          f"got {opt.controller!r}")
    if opt.plant not in PLANTS:
        raise LaunchError(f"--plant must be one of {', '.join(PLANTS)}, got {opt.plant!r}")
    if opt.no_state and opt.plant != "canopen":
        raise LaunchError("--no-state needs --plant canopen (the emulated drive then sends "
                          "no plant state, as a real seat)")
    if opt.estimator not in (None, "none", "kalman"):
        raise LaunchError(f"--estimator must be none or kalman, got {opt.estimator!r}")
    nodes = graph_nodes(opt.plant)
    specs = {n.name: {s.name: s for s in node_specs(n)} for n in _ALL_NODES}
    user = load_params_file(opt.params) if opt.params else {}
    merged: dict[str, dict] = {n.name: {} for n in _ALL_NODES}
    # 1. /** applies to every node that declares the key
    wildcard = user.pop("/**", {})
    for key, value in wildcard.items():
        owners = [n for n, s in specs.items() if key in s]
        if not owners:
            raise LaunchError(f"params file {opt.params!r}: unknown parameter {key!r} under "
                              "/** (no node declares it)")
        for n in owners:
            merged[n][key] = value
    for node, params in user.items():
        if node not in specs:
            raise LaunchError(f"params file {opt.params!r}: unknown node {node!r} (nodes: "
                              f"{', '.join(specs)})")
        for key, value in params.items():
            if key not in specs[node]:
                raise LaunchError(f"params file {opt.params!r}: unknown parameter {key!r} for "
                                  f"node {node} (declared: {', '.join(sorted(specs[node]))})")
            merged[node][key] = value
    # 2. command-line options
    dur = opt.drive_duration_s()
    merged["road_profile"].update(speed_kmh=float(opt.speed_kmh), seed=int(opt.seed),
                                  road_class=opt.road, road_csv=opt.road_csv or "",
                                  road_events=format_events(events))
    merged["road_profile"]["duration_s"] = dur + 2.0  # the road runs past the end of the drive
    merged["seat_sim"]["duration_s"] = dur
    merged["seat_sim"].setdefault("min_subscribers", 2)   # + the recorder
    merged["seat_driver"].setdefault("min_subscribers", 2)
    merged["seat_canopen"]["duration_s"] = dur
    merged["seat_canopen"].setdefault("min_subscribers", 2)
    if opt.no_state:
        merged["seat_canopen"]["state_block"] = False
    if opt.lockstep:
        # lockstep runs as fast as the machine lets it, and waits out any stall of it: the
        # heartbeats of host and drive are watched on the wall clock, so on a loaded machine
        # give them the room the rest of the lockstep graph has (a params file's values win)
        merged["seat_canopen"].setdefault("consumer_ms", LOCKSTEP_HEARTBEAT_MS)
        merged["seat_canopen"].setdefault("drive_timeout_ms", LOCKSTEP_HEARTBEAT_MS)
    merged["lqr_controller"]["controller"] = opt.controller
    if opt.estimator is not None:
        merged["lqr_controller"]["estimator"] = opt.estimator
    ns = opt.namespace.rstrip("/")
    merged["recorder"]["topics"] = [
        (t if t.startswith("/") else f"{ns}/{t}") + ":" + ty for t, ty in RECORDED_TOPICS.items()]
    if opt.network:
        merged["foxglove_bridge"].setdefault("host", "0.0.0.0")
    if opt.live_port is not None:
        merged["foxglove_bridge"]["port"] = int(opt.live_port)
    for node, params in opt.extra.items():
        merged[node].update(params)
    # not in lockstep: its result does not depend on the scheduling, and its loop threads
    # never sleep; at SCHED_FIFO they held a core while the readers' FIFO middleware threads,
    # spinning on locks held by normal threads, stalled the drive for seconds at a time (a
    # 20 s drive stepped for 133 s with the profile, 23 s without, same machine and load)
    if opt.rt and not opt.lockstep:              # a params file's own values win
        for node, params in rt_profile(opt.plant).items():
            for key, value in params.items():
                merged[node].setdefault(key, value)
    if opt.lockstep:
        # the plant (the simulator, or the driver with the emulator in lockstep) owns time
        merged[PLANTS[opt.plant]]["lockstep"] = True
        merged["lqr_controller"]["lockstep"] = True
    if opt.no_state and merged["lqr_controller"].get("estimator", "none") != "kalman":
        raise LaunchError("--no-state needs --estimator kalman: without the plant state the "
                          "controller runs on a Kalman estimate from the bus signals")
    # 3. validate every value, and the physics of the plant parameters
    for node, params in merged.items():
        for key, value in params.items():
            try:
                validate_value(specs[node][key], value, node)
            except ParamSpecError as exc:
                raise LaunchError(str(exc)) from None
        plant = {k: v for k, v in params.items() if k in BusSeatParams.__dataclass_fields__}
        if plant:
            try:
                BusSeatParams(**plant)
            except ValueError as exc:
                raise LaunchError(f"{node}: {exc}") from None
    try:                                 # what the specs cannot say (as the nodes do)
        check_recorder_params(merged["recorder"], "recorder")
        check_bridge_params(merged["foxglove_bridge"], "foxglove_bridge")
    except ParamSpecError as exc:
        raise LaunchError(str(exc)) from None
    if opt.lockstep:
        # every node but the plant, which owns /clock, follows the simulated clock (the
        # road node's section is inert with --plant driver: the emulator has the road)
        for node in ("lqr_controller", "comfort_monitor", "road_profile"):
            merged[node]["use_sim_time"] = True
    # sections for every node (those not started, e.g. seat_sim with --plant driver, are
    # inert; the emulator reads its plant from the seat_sim section)
    del nodes
    return {n: {"ros__parameters": p} for n, p in merged.items()}


def emulator_args(opt: RunOptions, params: dict) -> list[str]:
    """Command line of the hardware emulator for ``--plant driver`` (same road and plant)."""
    import sys
    args = [sys.executable, "-m", "seat_hardware.emulator", "--port", "0",
            "--road-class", opt.road, "--seed", str(opt.seed), "--speed",
            str(opt.speed_kmh), "--duration-s", str(opt.drive_duration_s())]
    if opt.road_csv:
        args += ["--road-csv", opt.road_csv]
    for ev in parse_events(opt.road_events):
        args += ["--road-event", format_event(ev)]
    plant = {k: v for k, v in params["seat_sim"]["ros__parameters"].items()
             if k in BusSeatParams.__dataclass_fields__}
    for k, v in plant.items():
        args += ["--plant", f"{k}={v}"]
    # the emulator stands in for the seat's controller board: with real-time settings on,
    # it runs at the driver's priority
    rt = params.get("seat_driver", {}).get("ros__parameters", {}).get("rt_priority", 0)
    if rt:
        args += ["--rt-priority", str(int(rt))]
    if opt.lockstep:
        args += ["--lockstep"]
    # the link's protocol: version 2 with the driver's key file, or version 1 if asked
    drv = params.get("seat_driver", {}).get("ros__parameters", {})
    if drv.get("insecure_link"):
        args += ["--insecure-link"]
    elif drv.get("key_file"):
        args += ["--key-file", str(drv["key_file"])]
    return args


def write_params(params: dict, path: Path) -> Path:
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return path

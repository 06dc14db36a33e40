"""``--plant canopen``: the CAN hub and the emulated drive behind the CANopen driver (no rclpy).

The hub (``python -m seat_canopen.hub``) is the stand-in for the wire; its bus log goes
beside the bag (``RUN/bus.asc``, Vector ASC, python-can's reader opens it). The emulated
drive (``python -m seat_canopen.drive``) computes the same road and plant as the simulator
would, with the simulator's command timeout as its RPDO deadline, and writes its own record
(``RUN/logs/drive.json``). The driver node reaches the hub on its socketcand port.
"""
from __future__ import annotations

import sys
from pathlib import Path

from road_profile.events import format_event, parse_events
from seat_common.interfaces import COMMAND_TIMEOUT_S
from seat_sim.params import BusSeatParams

__all__ = ["hub_args", "drive_args", "BUS_LOG", "DRIVE_RECORD"]

BUS_LOG = "bus.asc"
DRIVE_RECORD = "drive.json"


def _rt(params: dict) -> list[str]:
    """With the real-time profile, the hub and the drive run at the driver's priority (they
    stand in for the wire and the drive's own controller, which wait for no scheduler)."""
    rt = params.get("seat_canopen", {}).get("ros__parameters", {}).get("rt_priority", 0)
    return ["--rt-priority", str(int(rt))] if rt else []


def hub_args(run_dir: Path, params: dict | None = None) -> list[str]:
    """Command line of the hub, logging every frame to ``run_dir/bus.asc``."""
    return [sys.executable, "-m", "seat_canopen.hub", "--log", str(run_dir / BUS_LOG),
            "--summary", str(run_dir / "logs" / "hub_summary.json"), *_rt(params or {})]


def drive_args(opt, params: dict, socketcand_port: int, run_dir: Path) -> list[str]:
    """Command line of the emulated drive on the hub's socketcand port (same road and
    plant as the simulator's section of ``params``)."""
    sim = params["seat_sim"]["ros__parameters"]
    drv = params["seat_canopen"]["ros__parameters"]
    args = [sys.executable, "-m", "seat_canopen.drive", "--interface", "socketcand",
            "--channel", "can0", "--bus-options",
            f"host=127.0.0.1,port={socketcand_port},tcp_tune=true",
            "--node-id", str(drv.get("node_id", 3)), "--road-class", opt.road,
            "--seed", str(opt.seed), "--speed", str(opt.speed_kmh),
            "--rate-hz", str(drv.get("rate_hz", 1000.0)),
            "--watchdog-ms", str(1e3 * sim.get("command_timeout_s", COMMAND_TIMEOUT_S)),
            "--record", str(run_dir / "logs" / DRIVE_RECORD)]
    if "eds" in drv:
        args += ["--eds", str(drv["eds"])]
    if opt.road_csv:
        args += ["--road-csv", opt.road_csv]
    for ev in parse_events(opt.road_events):
        args += ["--road-event", format_event(ev)]
    for k, v in sim.items():
        if k in BusSeatParams.__dataclass_fields__:
            args += ["--plant", f"{k}={v}"]
    if not drv.get("state_block", True):
        args += ["--no-state"]
    return args + _rt(params)

"""``seatstack bench --plant canopen``: the 1 kHz loop over the CAN bus beside the UDP
driver and the simulator, one after the other in the same bench run, measured the same way
(no rclpy here).

Each variant is a real-time ``seatstack run`` drive (its own launcher code, the LQR on the
full state, the same road and seed): ``sim`` (the simulator node), ``driver`` (the UDP
driver node and the hardware emulator) and ``canopen`` (the CANopen driver node, the CAN
hub and the emulated CiA 402 drive); each one's a_w against the offline engine's. From the
plant's own record (/seat/applied in the bag): the fresh, missed (held) and passive steps;
from the plant's last status: the state-to-command latency p50 and p99 (the command's
arrival at the plant minus the sample's publication) [ms]; from /proc: each process's CPU over the
stepping phase (% of one core); for ``canopen`` the bus log: bus load, SYNC jitter and the
SYNC-to-RPDO latency. Written with :func:`seat_common.results.write_results`.
"""
from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path

import numpy as np

__all__ = ["run_plants", "PLANT_MODULES"]

#: python module -> process name of everything a driver run starts
PLANT_MODULES = {
    "seat_control.nodes.controller_node": "lqr_controller",
    "seat_control.nodes.comfort_monitor_node": "comfort_monitor",
    "seat_telemetry.nodes.recorder_node": "recorder",
    "seat_hardware.nodes.driver_node": "seat_driver",
    "seat_hardware.emulator": "emulator",
    "seat_canopen.nodes.canopen_driver_node": "seat_canopen",
    "seat_canopen.hub": "can_hub",
    "seat_canopen.drive": "can_drive",
    "seat_sim.nodes.sim_node": "seat_sim",
    "road_profile.nodes.road_node": "road_profile",
}
_PLANT_NODE = {"sim": "seat_sim", "driver": "seat_driver", "canopen": "seat_canopen"}
SEED = 4


def _variant(plant: str, duration_s: float, rt: bool, domain_id: int | None,
             root: Path) -> dict:
    from seat_analysis.extract import load_run
    from seat_common.interfaces import APPLIED_FRESH, APPLIED_HELD, APPLIED_PASSIVE
    from seatstack.commands.run import launch_graph
    from seatstack.launch.cpu import DriveCpuWatch
    from seatstack.launch.graph import RunOptions
    run_dir = root / plant
    (run_dir / "logs").mkdir(parents=True)
    node = _PLANT_NODE[plant]
    opt = RunOptions(road="B", speed_kmh=100.0, controller="lqr", duration_s=duration_s,
                     rt=rt, plant=plant, seed=SEED)
    # (read every 20 ms: the UDP driver exits soon after its device reports the end)
    watch = DriveCpuWatch(os.getpid(), run_dir / "logs" / f"{node}.log", PLANT_MODULES,
                          launcher_tid=threading.get_native_id(), period_s=0.02)
    watch.start()
    try:
        launch_graph(opt, run_dir, domain_id=domain_id, progress=False, status=False,
                     extra_wait_s=duration_s + 120.0)
    finally:
        watch.stop.set()
        watch.join(30.0)
    d = load_run(run_dir)
    why = np.asarray(d.applied_why)
    diag = (d.last_diagnostic(node) or {}).get("values", {})
    out = dict(plant=plant, steps=int(why.size),
               fresh=int(np.sum(why == APPLIED_FRESH)), held=int(np.sum(why == APPLIED_HELD)),
               passive=int(np.sum(why == APPLIED_PASSIVE)),
               latency_ms_p50=_num(diag.get("latency_p50_ms")),
               latency_ms_p99=_num(diag.get("latency_p99_ms")),
               cpu_percent={n: (None if v is None else round(v, 1))
                            for n, v in watch.cpu_percent.items()},
               cpu_window_s=watch.window_s)
    out["missed_fraction"] = (out["steps"] - out["fresh"]) / max(out["steps"], 1)
    from seat_analysis.summary import uniform_accel
    from seat_control.comfort import evaluate
    a, _missing = uniform_accel(d)
    out["aw_rms"] = float(evaluate(a, 1000.0).aw_rms)
    if plant == "canopen":
        from seat_canopen.buslog import analyze_bus_log
        b = analyze_bus_log(run_dir / "bus.asc", applied_why=why)
        out["bus"] = dict(load_max_nominal=b["load_max"]["nominal"],
                          load_max_worst=b["load_max"]["worst"],
                          frames_per_cycle=b["per_cycle"].get("frames"),
                          sync_period_ms_mean=b["sync"]["period_ms_mean"],
                          sync_jitter_ms_p99=b["sync"]["jitter_ms_p99"],
                          sync_to_rpdo_ms_p50=b["sync_to_rpdo"]["p50_ms"],
                          sync_to_rpdo_ms_p99=b["sync_to_rpdo"]["p99_ms"])
    return out


def _num(v):
    try:
        return None if v is None else float(v)
    except (TypeError, ValueError):
        return None


def run_plants(duration_s: float, rt: bool, domain_id: int | None,
               results_dir: str | None = None) -> dict:
    """Both variants, the UDP driver first; the figures, also written to the results."""
    from seat_common.results import write_results
    from seat_study.engine import Scenario, run_scenario
    with tempfile.TemporaryDirectory(prefix="seatstack_bench_plants_") as tmp:
        rows = [_variant(p, duration_s, rt, domain_id, Path(tmp))
                for p in ("sim", "driver", "canopen")]
    off = run_scenario(Scenario(road_class="B", speed_kmh=100.0, seed=SEED, controller="lqr",
                                distance_m=None, duration_s=duration_s)).metrics.aw_rms
    for r in rows:
        r["aw_rms_offline"] = off
        r["aw_vs_offline"] = r["aw_rms"] / off - 1.0
    table = []
    for r in rows:
        cpu = r["cpu_percent"]
        table.append({"plant": r["plant"], "steps": r["steps"], "fresh": r["fresh"],
                      "held": r["held"], "passive": r["passive"],
                      "latency p50 ms": r["latency_ms_p50"],
                      "latency p99 ms": r["latency_ms_p99"],
                      "a_w m/s^2": round(r["aw_rms"], 5),
                      "a_w vs offline %": round(100 * r["aw_vs_offline"], 2),
                      "plant CPU %": cpu.get(_PLANT_NODE[r["plant"]]),
                      "device CPU %": cpu.get("emulator", cpu.get("can_drive")),
                      "hub CPU %": cpu.get("can_hub"),
                      "controller CPU %": cpu.get("lqr_controller"),
                      "bus load % (worst)": None if "bus" not in r else
                      round(100 * r["bus"]["load_max_worst"], 1)})
    write_results("bench_plants", {"duration_s": duration_s, "rt": rt, "seed": SEED,
                                   "aw_rms_offline": off, "variants": rows},
                  table, title="The 1 kHz loop: simulator, UDP driver and CANopen driver, "
                               "same run",
                  notes="Real-time drives of the LQR on the full state, road B at 100 km/h, "
                        f"seed {SEED}, one after the other (docs/performance.md, 'Driver "
                        "plants'). fresh/held/passive: the plant's own record; latency: the "
                        "command's arrival at the plant minus the sample's publication; a_w: "
                        "from the bag's seat accelerometer, against the offline engine's on "
                        "the same road; CPU: % of one core over the stepping phase; bus "
                        "load: the busiest second of the bus log at 1 Mbit/s with worst-case "
                        "bit stuffing.",
                  out_dir=results_dir)
    return {"variants": rows, "table": table}

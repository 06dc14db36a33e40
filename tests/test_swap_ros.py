"""Swap proof: the same drive with the simulator node and with the actuator driver plus the
hardware emulator: the same bag topics and types, the same plant on the same road (exact:
each run's states are the simulator's kernel, on the simulator run's road, under the
commands that run's plant says it applied), and the same comfort.

Both drives run in lockstep (the emulator's ``--lockstep``: the device steps once the answer
arrived), so the comparison holds by design, whatever the load: both apply the fresh answer
at every step, and they differ only by the protocol's float32 rounding. In real time the
two differ by which answers came in time, a benchmark figure (docs/performance.md)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from seat_control.comfort import evaluate
from seat_analysis.extract import load_run
from seat_analysis.summary import uniform_accel

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
DRIVE_S = 5          # [s] of simulated time per drive
STEPS = DRIVE_S * 1000


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    out = {}
    for plant in ("sim", "driver"):
        d = tmp_path_factory.mktemp(plant) / "run"
        p = subprocess.run([*SEATSTACK, "run", "--quiet", "--no-offline", "--plant", plant,
                            "--lockstep", "--no-rt", "--bag", str(d), "--road", "C", "--speed", "80",
                            "--seed", "2", "--duration", str(DRIVE_S)],
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, f"{plant}: {p.stdout[-1500:]} {p.stderr[-1500:]}"
        out[plant] = load_run(d)
        out[f"{plant}_dir"] = d
    return out


def test_same_topics_and_types(both):
    core = {"/seat/imu", "/seat/state", "/seat/actuator_cmd", "/bus/tyre_force",
            "/diagnostics", "/comfort/aw_rms"}
    for t in core:
        assert both["sim"].topics[t] == both["driver"].topics[t], t


def test_both_plants_are_the_simulators_kernel_on_the_same_road(both):
    """Replaying each run's record of the commands applied (the simulator's /seat/applied; the
    driver's, with the u the device reported) through the simulator's kernel, on the road the
    simulator run recorded, gives that run's recorded states."""
    from seat_analysis.resim import plant_from_run, resimulate, road_from_bag
    zeta = road_from_bag(both["sim_dir"] / "graph")
    for plant, tol in (("sim", 1e-9), ("driver", 1e-5)):
        run = both[plant]
        # lockstep: the bag holds the whole drive (the plant let the recorder catch up)
        res = resimulate(run, zeta, plant_from_run(both["sim_dir"]))
        print(f"\n{plant}: {res.steps} of {res.steps_total} steps replayed in "
              f"{res.segments} stretches, max relative error {res.max_rel_error:.1e}")
        # the driver reports u as float32: the replay differs by that rounding only
        assert res.steps == res.steps_total == STEPS and res.segments == 1, (plant, res)
        assert res.max_rel_error <= tol, (plant, res)


def test_same_commands_and_comfort(both):
    """Every step of both drives applied the fresh answer; the commands agree to the
    protocol's float32 rounding, and so does the comfort (a_w RMS to 0.1 %)."""
    from seat_common.interfaces import APPLIED_FRESH
    aw = {}
    for plant in ("sim", "driver"):
        run = both[plant]
        assert np.all(run.applied_why == APPLIED_FRESH), plant
        assert np.all(run.applied_age == 0) and len(run.applied_u) == STEPS, plant
        a, missing = uniform_accel(run)
        assert missing == 0, plant
        aw[plant] = evaluate(a, 1000.0).aw_rms
    u_sim, u_drv = both["sim"].applied_u, both["driver"].applied_u
    assert np.max(np.abs(u_drv - u_sim)) <= 1e-3 * np.max(np.abs(u_sim))
    diff = aw["driver"] / aw["sim"] - 1
    print(f"\na_w RMS: sim {aw['sim']:.6f}, driver {aw['driver']:.6f} m/s^2 "
          f"({100 * diff:+.4f} %)")
    assert abs(diff) <= 1e-3


def test_the_driver_run_speaks_protocol_v2_with_a_key_of_its_own(both):
    """``seatstack run --plant driver`` made a key for the emulator it started: both ends
    spoke version 2 under it, the key is gone after the run and in no log or params file."""
    d = both["driver_dir"]
    emu = (d / "logs" / "emulator.log").read_text()
    drv = (d / "logs" / "seat_driver.log").read_text()
    assert "protocol version 2, key " in emu and "WARNING" not in emu
    assert "protocol version 2 on udp" in drv and "insecure" not in drv
    key_file = [ln for ln in (d / "params.yaml").read_text().splitlines() if "key_file" in ln]
    assert key_file == [f"    key_file: {d / 'link.key'}"]
    assert not (d / "link.key").exists()


def test_emulator_gets_the_drive_and_the_drivers_priority():
    """--plant driver: the emulator drives the same road and plant, at the driver's priority
    (one above it measured worse here: more held commands)."""
    from seatstack.launch.graph import RunOptions, build_params, emulator_args
    # --no-rt: no priority for either
    opt = RunOptions(road="C", speed_kmh=80, seed=2, duration_s=8.0, plant="driver", rt=False)
    params = build_params(opt)
    args = emulator_args(opt, params)
    pairs = dict(zip(args[3::2], args[4::2]))
    assert pairs["--road-class"] == "C" and pairs["--seed"] == "2"
    assert float(pairs["--speed"]) == 80 and "--rt-priority" not in args
    params["seat_driver"]["ros__parameters"]["rt_priority"] = 50
    args = emulator_args(opt, params)
    assert args[args.index("--rt-priority") + 1] == "50"
    # the real-time profile (the default): the driver's loop priority, whatever it is
    opt = RunOptions(road="C", speed_kmh=80, seed=2, duration_s=8.0, plant="driver")
    params = build_params(opt)
    args = emulator_args(opt, params)
    rt = params["seat_driver"]["ros__parameters"]["rt_priority"]
    assert rt > 0 and args[args.index("--rt-priority") + 1] == str(rt)
    # lockstep: the driver and the emulator both (the device waits for each answer)
    opt = RunOptions(road="C", speed_kmh=80, seed=2, duration_s=8.0, plant="driver",
                     lockstep=True)
    params = build_params(opt)
    assert "--lockstep" in emulator_args(opt, params)
    assert params["seat_driver"]["ros__parameters"]["lockstep"] is True
    assert params["lqr_controller"]["ros__parameters"]["lockstep"] is True
    assert params["comfort_monitor"]["ros__parameters"]["use_sim_time"] is True

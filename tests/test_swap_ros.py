"""Swap proof: the same drive with the simulator node and with the actuator driver plus the
hardware emulator: the same bag topics and types, the same plant on the same road (exact:
each run's states are the simulator's kernel, on the simulator run's road, under the
commands that run's plant says it applied), and the same comfort (within 3 %).

The comfort claim is the one timing-dependent figure here, and it stays so: the two runs
apply different commands (which answers arrive within the timeout, which are held, differs
with the scheduling), and the driver path has no lockstep mode (the emulator steps on its
own clock), so it cannot be made deterministic. It is asserted through conftest's
comfort_claim; the replays show that any difference comes from the commands alone."""
from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import StealMeter, comfort_claim

from seat_control.comfort import evaluate
from seatstack.analysis.extract import load_run
from seatstack.summary import uniform_accel

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]


#: the loop threads of the plant (simulator, or driver + emulator) and of the controller at
#: SCHED_FIFO 50, as on a bench PC (docs/performance.md, `--rt`): other processes of this
#: machine cannot preempt them. It does not help against the hypervisor (steal, see
#: conftest.STEAL_LIMIT). Without the privilege the nodes log that it was not applied.
RT_PARAMS = """\
seat_sim:
  ros__parameters: {rt_priority: 50}
seat_driver:
  ros__parameters: {rt_priority: 50}
lqr_controller:
  ros__parameters: {rt_priority: 50}
"""


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    out = {}
    pf = tmp_path_factory.mktemp("swap_params") / "rt.yaml"
    pf.write_text(RT_PARAMS)
    meter = StealMeter()
    for plant in ("sim", "driver"):
        d = tmp_path_factory.mktemp(plant) / "run"
        p = subprocess.run([*SEATSTACK, "run", "--quiet", "--no-offline", "--plant", plant,
                            "--bag", str(d), "--road", "C", "--speed", "80", "--seed", "2",
                            "--duration", "8", "--params", str(pf)],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, f"{plant}: {p.stdout[-1500:]} {p.stderr[-1500:]}"
        out[plant] = load_run(d)
        out[f"{plant}_dir"] = d
    out["steal"] = meter.fraction()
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
    from seatstack.analysis.resim import plant_from_run, resimulate, road_from_bag
    zeta = road_from_bag(both["sim_dir"] / "graph")
    for plant, tol in (("sim", 1e-9), ("driver", 1e-5)):
        run = both[plant]
        # every stretch of steps whose states and applied command the bag holds (how much of
        # the drive that is depends on the recorder keeping up: printed, not asserted)
        res = resimulate(run, zeta, plant_from_run(both["sim_dir"]))
        print(f"\n{plant}: {res.steps} of {res.steps_total} steps replayed in "
              f"{res.segments} stretches, max relative error {res.max_rel_error:.1e}")
        # the driver reports u as float32: the replay differs by that rounding only
        assert res.steps > 0 and res.max_rel_error <= tol, (plant, res)


def test_same_comfort_within_3_percent(both):
    aw, lost = {}, {}
    for plant in ("sim", "driver"):
        run = both[plant]
        a, missing = uniform_accel(run)
        lost[plant] = missing / max(1, len(a))
        aw[plant] = evaluate(a, 1000.0).aw_rms
    diff = aw["driver"] / aw["sim"] - 1
    # the figure needs both bags nearly complete (the recorder kept up)
    comfort_claim(abs(diff) <= 0.03 and max(lost.values()) < 0.02,
                  f"a_w RMS: sim {aw['sim']:.4f}, driver {aw['driver']:.4f} m/s^2 "
                  f"({100 * diff:+.2f} %, limit 3 %); accelerometer samples not in the bag: "
                  f"sim {100 * lost['sim']:.1f} %, driver {100 * lost['driver']:.1f} % "
                  "(limit 2 %)", both["steal"])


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

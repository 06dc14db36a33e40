"""``seatstack soak`` for 30 s with a controller SIGKILL + restart every 10 s (real graph).

The 10-minute figures are in docs/safety.md; this checks that the report is complete and
right on a short run, from what holds by design: each fault found in the plant's own record
(/seat/applied) as a switch to u = 0 exactly one command timeout (10 steps) after the state
the held command answered, every recorded step within the plant's command rule and the
physics replayed exactly from the record, the recorder's losses on the plant's topics
accounted exactly (how many: a figure), every command the plant applied in the recorder's copy except a killed controller's last
ones, the bags readable by two independent readers, memory figures per process.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

DURATION_S = 30


@pytest.fixture(scope="module")
def soak(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("soak") / "run"
    # at nice -10, as the fault tests' graphs: unrelated load on a shared test machine must
    # not starve the graph (the faults are injected by the soak itself); and with normal
    # scheduling (--no-rt), as they: the report's claims hold by design under any
    # scheduling, and on a 2-core machine the real-time profile's SCHED_FIFO threads can
    # take both cores from the recorder
    nice = ["nice", "-n", "-10"] if os.geteuid() == 0 else []
    p = subprocess.run([*nice, sys.executable, "-m", "seatstack.cli", "soak", "--duration",
                        str(DURATION_S), "--fault-period", "10", "--warmup", "5", "--no-rt",
                        "--json", "--bag", str(run_dir)], capture_output=True, text=True,
                       timeout=300, env=dict(os.environ))
    assert p.returncode in (0, 1), p.stderr
    return p, json.loads(p.stdout), run_dir


def test_soak_reports_ok_and_exits_0(soak):
    p, r, run_dir = soak
    assert p.returncode == 0 and r["ok"], json.dumps(
        {k: r[k] for k in ("faults", "trips", "record")})
    assert r["run_dir"] == str(run_dir)
    assert r["returncodes"]["seat_sim"] == 0 and r["returncodes"]["recorder"] == 0


def test_the_plants_record_obeys_its_rule_and_replays_the_physics(soak):
    _p, r, _d = soak
    rec = r["record"]
    # one record per step: the plant published DURATION_S * 1000 of them (its counter,
    # test_the_recorders_losses_are_accounted_exactly); the bag holds those the recorder kept
    assert 0 < rec["steps"] <= DURATION_S * 1000
    assert rec["timeout_steps"] == 10
    assert rec["rule_violations"] == 0, rec["rule_violations_first"]
    assert rec["resim_max_rel_error"] is not None and rec["resim_max_rel_error"] <= 1e-9, rec
    # (the share of the drive re-simulated is the share of states the recorder kept: a
    # real-time figure, printed; seen 0.9966 on a loaded machine)
    assert 0.0 < rec["resim_coverage"] <= 1.0
    print(f"\nre-simulated {rec['resim_coverage']:.4f} of the drive")


def test_every_injected_fault_trips_the_watchdog_at_the_timeout(soak):
    _p, r, _d = soak
    # one fault at 10 s of drive time; a second one 10 s after the restarted controller is
    # up, if that is still within the drive (its start-up takes seconds on a loaded machine)
    assert 1 <= len(r["faults"]) <= 2
    for f in r["faults"]:
        # the plant's rule: u = 0 from the step where the held command is 10 steps old
        # (command_timeout_s = 10 ms at 1 kHz), read from its own record; its ERROR on
        # /diagnostics says the same (it reports a fail-passive event when it goes passive
        # after a fresh step: none if only held commands came since its last one)
        assert f["trip_steps"] == 10 and f["trip_ms"] == 10.0, f
        assert f["plant_reported_age_ms"] in (None, 10.0), f
        # passive until the new controller answers: it is started 1 s after the kill
        assert f["passive_s"] > 0.5, f
    t = r["trips"]
    assert t["count"] >= len(r["faults"]) and t["injected"] == len(r["faults"])
    assert t["onset_not_recorded"] == 0
    # every switch to u = 0 in the drive, injected or not, at exactly the timeout
    assert t["reaction_steps_min"] == t["reaction_steps_max"] == 10
    assert len(t["all"]) == t["count"]


def test_the_recorders_losses_are_accounted_exactly(soak):
    """What the plant published (its own counters) = what the bag holds + what the report
    calls lost. How much a real-time recorder loses depends on its keeping up: a figure,
    printed (seen: 99 of 30001 states on a loaded machine; 0 in a lockstep drive by design,
    tests/test_graph_ros.py)."""
    _p, r, _d = soak
    lines = []
    # every step's record; every sample but those a bounded catch-up skipped (counted)
    skipped = int(r["plant"]["samples_skipped"])
    samples = DURATION_S * 1000 + 1 - skipped
    for topic, n in (("/seat/state", samples), ("/seat/imu", samples),
                     ("/bus/tyre_force", samples), ("/seat/applied", DURATION_S * 1000)):
        e = r["loss"][topic]
        assert e["published"] == n and e["lost"] >= 0, (topic, e)
        assert e["recorded"] + e["lost"] == e["published"], (topic, e)
        lines.append(f"{topic} {e['lost']}")
    print("\nrecorder losses: " + ", ".join(lines) + f"; samples skipped by the plant {skipped}")
    cmd = r["loss"]["/seat/actuator_cmd"]
    n = len(r["faults"])
    assert len(cmd["per_instance"]) == n + 1                   # one restart per fault
    assert sum(i["killed"] for i in cmd["per_instance"]) == n
    # every command the plant applied is in the recorder's copy, except the last ones of a
    # SIGKILLed controller (sent, applied, not yet delivered to the recorder: a fact of DDS)
    for inst in cmd["per_instance"]:
        if inst["killed"]:                 # it was up for 10 s (the soak waits for that)
            assert inst["applied_commands"] > 0, inst
            assert inst["not_recorded_only_at_the_end"], inst
        else:                              # stopped cleanly: its copy is complete
            assert inst["applied_not_recorded"] == 0, inst


def test_final_bags_open_with_rosbags_and_mcap(soak):
    _p, r, _d = soak
    for name in ("graph", "comfort"):
        e = r["integrity"][name]
        assert e["ok"], e
        assert e["rosbags"]["messages"] == e["mcap"]["messages"]
    assert r["integrity"]["graph"]["mcap"]["messages"]["/seat/state"] == \
        r["loss"]["/seat/state"]["recorded"]


def test_memory_is_reported_for_every_process(soak):
    _p, r, _d = soak
    rss = r["rss"]
    controllers = ["lqr_controller"] + [f"lqr_controller_{i + 1}" for i in range(len(r["faults"]))]
    for name in ("recorder", "comfort_monitor", "road_profile", "seat_sim", *controllers):
        assert name in rss and rss[name]["samples"] >= 3, (name, rss.get(name))
    for name in ("recorder", "comfort_monitor", "road_profile", "seat_sim"):
        assert rss[name]["rss_end_mb"] > 10 and "growth_mb_per_min" in rss[name]

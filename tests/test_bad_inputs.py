"""Malformed input, everywhere a user can give some: node parameters, params files, the
options of every command, road CSVs, road events and bag paths (the table in
docs/safety.md).

Each case is a real subprocess (the ``seatstack`` CLI or a node). Each must end with the
documented exit code, print exactly one line on stderr, ``ERROR: <message>`` with the exact
message below, no traceback, and leave nothing behind: no run directory (no half-started
graph) and no process whose command line names the case's directory. The cases run in
parallel (they are mostly Python start-up time).
"""
from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from seat_control.controllers import CONTROLLERS

CLI = [sys.executable, "-m", "seatstack.cli"]
#: the one table of the controllers, as every error lists it
CTLS = ", ".join(CONTROLLERS)


def _node(module: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-m", module, "--ros-args", *ros_args]


SIM, CTL, MON = ("seat_sim.nodes.sim_node", "seat_control.nodes.controller_node",
                 "seat_control.nodes.comfort_monitor_node")
ROAD, REC = "road_profile.nodes.road_node", "seat_telemetry.nodes.recorder_node"
CLASSES = "A, B, C, D, ISO-A, ISO-B, ISO-C, ISO-D, ISO-E, ISO-F, ISO-G, ISO-H"
NODES = ("recorder, comfort_monitor, lqr_controller, road_profile, seat_sim, seat_driver, "
         "seat_canopen, foxglove_bridge")
BRIDGE = "seat_telemetry.nodes.bridge_node"

#: (id, argv, exit code, the exact stderr line). {d} is the case's own directory (holding
#: the input files written by _inputs); {run} a run directory that must never appear.
CASES = [
    # ---- node parameters (python -m <node> --ros-args -p ...): refused before anything runs
    ("param-sim-range", _node(SIM, "-p", "rate_hz:=5.0"), 2,
     "ERROR: seat_sim: parameter rate_hz: Invalid parameter value (5.0) for parameter. "
     "Reason: Parameter rate_hz out of range Min: 10.0, Max: 10000.0, value: 5.0: rate_hz"),
    ("param-sim-type", _node(SIM, "-p", "rate_hz:=fast"), 2,
     "ERROR: seat_sim: parameter rate_hz: Trying to set parameter 'rate_hz' to 'fast' of type "
     "'STRING', expecting type 'DOUBLE': rate_hz"),
    ("param-sim-unknown-key", _node(SIM, "--params-file", "{d}/sim_typo.yaml"), 2,
     "ERROR: seat_sim: unknown parameter 'dration_s' (declared: {sim_declared})"),
    ("param-controller-choice", _node(CTL, "-p", "controller:=pdi"), 2,
     f"ERROR: lqr_controller: parameter controller must be one of {CTLS}, got 'pdi'"),
    ("param-controller-gain", _node(CTL, "-p", "K:=[1.0,2.0]"), 2,
     "ERROR: lqr_controller: parameter K must have 7 values, got [1.0, 2.0]"),
    ("param-controller-delta", _node(CTL, "-p", "delta:=0.0"), 2,
     "ERROR: lqr_controller: parameter delta must be > 0, got 0.0"),
    ("param-monitor-range", _node(MON, "-p", "fs_hz:=10.0"), 2,
     "ERROR: comfort_monitor: parameter fs_hz: Invalid parameter value (10.0) for parameter. "
     "Reason: Parameter fs_hz out of range Min: 50.0, Max: 100000.0, value: 10.0: fs_hz"),
    ("param-road-class", _node(ROAD, "-p", "road_class:=Q"), 2,
     f"ERROR: road_profile: unknown road class 'Q'; valid names (case-insensitive): {CLASSES}"),
    ("param-road-speed", _node(ROAD, "-p", "speed_kmh:=-3.0"), 2,
     "ERROR: road_profile: parameter speed_kmh: Invalid parameter value (-3.0) for parameter. "
     "Reason: Parameter speed_kmh out of range Min: 0.0, Max: 300.0, value: -3.0: speed_kmh"),
    ("param-bridge-host", _node(BRIDGE, "-p", "host:=localhost"), 2,
     "ERROR: foxglove_bridge: parameter host must be an IPv4 address such as 127.0.0.1 or "
     "0.0.0.0, got 'localhost'"),
    ("param-recorder-size", _node(REC, "-p", "max_bag_size:=-5", "-p", "bag_dir:={run}"), 2,
     "ERROR: recorder: parameter max_bag_size: Invalid parameter value (-5) for parameter. "
     "Reason: Parameter max_bag_size out of range. Min: 0, Max: 4611686018427387904, "
     "value: -5: max_bag_size"),
    ("param-recorder-topic", _node(REC, "-p", "topics:=[seat/imu]", "-p", "bag_dir:={run}"),
     2, "ERROR: recorder: topics entry 'seat/imu': the topic must be an absolute name like "
        "'/seat/imu' (optionally ':pkg/msg/Type')"),
    ("param-recorder-preset", _node(REC, "-p", "storage_preset_profile:=fastwrite", "-p",
                                    "bag_dir:={run}"), 2,
     "ERROR: recorder: parameter storage_preset_profile must be one of none, zstd_fast, "
     "zstd_default, zstd_small, got 'fastwrite'"),
    # ---- params files (seatstack run --params)
    ("params-unknown-key", CLI + ["run", "--bag", "{run}", "--params", "{d}/key.yaml"], 2,
     "ERROR: params file '{d}/key.yaml': unknown parameter 'gain' for node lqr_controller "
     "(declared: {ctl_declared})"),
    ("params-unknown-node", CLI + ["run", "--bag", "{run}", "--params", "{d}/node.yaml"], 2,
     f"ERROR: params file '{{d}}/node.yaml': unknown node 'seat_simulator' (nodes: {NODES})"),
    ("params-bad-yaml", CLI + ["run", "--bag", "{run}", "--params", "{d}/bad.yaml"], 2,
     "ERROR: params file '{d}/bad.yaml' is not valid YAML: while parsing a flow sequence"),
    ("params-wrong-type", CLI + ["run", "--bag", "{run}", "--params", "{d}/type.yaml"], 2,
     "ERROR: seat_sim: parameter rate_hz must be a number Hz, got 'fast'"),
    ("params-out-of-range", CLI + ["run", "--bag", "{run}", "--params", "{d}/range.yaml"], 2,
     "ERROR: lqr_controller: parameter state_timeout_s must be <= 1 s, got 5.0"),
    ("params-missing-file", CLI + ["run", "--bag", "{run}", "--params", "{d}/none.yaml"], 2,
     "ERROR: params file '{d}/none.yaml' does not exist"),
    ("params-no-ros-parameters", CLI + ["run", "--bag", "{run}", "--params", "{d}/nrp.yaml"],
     2, "ERROR: params file '{d}/nrp.yaml': node 'seat_sim' lacks 'ros__parameters'"),
    ("params-directory", CLI + ["run", "--bag", "{run}", "--params", "{d}"], 2,
     "ERROR: params file '{d}' is a directory"),
    # ---- seatstack run options
    ("run-live-port", CLI + ["run", "--bag", "{run}", "--live", "--live-port", "70000"], 2,
     "ERROR: foxglove_bridge: parameter port must be <= 65535, got 70000"),
    ("run-speed", CLI + ["run", "--bag", "{run}", "--speed", "-5"], 2,
     "ERROR: --speed must be a finite number > 0 km/h, got -5.0"),
    ("run-speed-nan", CLI + ["run", "--bag", "{run}", "--speed", "nan"], 2,
     "ERROR: --speed must be a finite number > 0 km/h, got nan"),
    ("run-road", CLI + ["run", "--bag", "{run}", "--road", "Q"], 2,
     f"ERROR: unknown road class 'Q'; valid names (case-insensitive): {CLASSES}"),
    ("run-controller", CLI + ["run", "--bag", "{run}", "--controller", "pdi"], 2,
     f"ERROR: --controller must be one of {CTLS}, got 'pdi'"),
    ("run-duration", CLI + ["run", "--bag", "{run}", "--duration", "0"], 2,
     "ERROR: --duration must be a finite number > 0 s, got 0.0"),
    ("run-seed", CLI + ["run", "--bag", "{run}", "--seed", "-1"], 2,
     "ERROR: --seed must be an integer >= 0, got -1"),
    ("run-namespace", CLI + ["run", "--bag", "{run}", "--namespace", "bad*ns"], 2,
     "ERROR: --namespace 'bad*ns' is not a ROS namespace: give an absolute name like /bench1 "
     "or /bus/seat_2 (letters, digits, _; no part may start with a digit)"),
    ("run-domain-id", CLI + ["run", "--bag", "{run}", "--domain-id", "300"], 2,
     "ERROR: --domain-id must be 0..232 (0..101 avoids the ephemeral ports), got 300"),
    # ---- road CSVs (read before any node starts)
    ("road-csv-missing", CLI + ["run", "--bag", "{run}", "--road-csv", "{d}/none.csv"], 2,
     "ERROR: road CSV '{d}/none.csv' not found"),
    ("road-csv-text", CLI + ["run", "--bag", "{run}", "--road-csv", "{d}/text.csv"], 2,
     "ERROR: {d}/text.csv line 3: non-numeric cell 'abc' in column 2"),
    ("road-csv-order", CLI + ["run", "--bag", "{run}", "--road-csv", "{d}/order.csv"], 2,
     "ERROR: {d}/order.csv line 4: distance 1.0 m is not greater than the previous 2.0 m "
     "(distances must be strictly increasing)"),
    ("road-csv-short", CLI + ["run", "--bag", "{run}", "--road-csv", "{d}/short.csv"], 2,
     "ERROR: {d}/short.csv: needs at least 2 rows (distance, elevation), got 0"),
    ("road-event-depth", CLI + ["run", "--bag", "{run}", "--road-event",
                                "pothole:d=-0.05,l=0.6@120"], 2,
     "ERROR: road event 'pothole:d=-0.05,l=0.6@120': Pothole.depth_m must be a finite number "
     "> 0 m, got -0.05"),
    # ---- bag paths
    ("run-bag-not-empty", CLI + ["run", "--bag", "{d}/full"], 2,
     "ERROR: bag directory '{d}/full' already exists and is not empty; choose a new --bag "
     "(recorded data is never overwritten)"),
    ("run-bag-unwritable", CLI + ["run", "--bag", "/proc/seatstack_bad_inputs/run"], 2,
     "ERROR: bag directory '/proc/seatstack_bad_inputs/run' is not writable: No such file or "
     "directory"),
    ("bag-info-missing", CLI + ["bag", "info", "{d}/none"], 2,
     "ERROR: bag directory {d}/none does not exist; check the path"),
    ("bag-info-no-mcap", CLI + ["bag", "info", "{d}/empty"], 2,
     "ERROR: bag directory {d}/empty holds no .mcap file; is it a rosbag2 MCAP bag?"),
    ("bag-info-not-mcap", CLI + ["bag", "info", "{d}/fakebag"], 2,
     "ERROR: {d}/fakebag/fake_0.mcap is not an MCAP file (bad magic); remove it from the bag "
     "directory"),
    ("bag-info-file", CLI + ["bag", "info", "{d}/fakebag/fake_0.mcap"], 2,
     "ERROR: {d}/fakebag/fake_0.mcap is not a bag directory (pass the directory that holds "
     "metadata.yaml and the .mcap files)"),
    ("bag-recover-missing", CLI + ["bag", "recover", "{d}/none"], 2,
     "ERROR: bag directory {d}/none does not exist; check the path"),
    ("bag-recover-not-mcap", CLI + ["bag", "recover", "{d}/fakebag"], 2,
     "ERROR: {d}/fakebag/fake_0.mcap is not an MCAP file (bad magic); it cannot be recovered"),
    # ---- the other commands
    ("study-class", CLI + ["study", "--out", "{run}", "--classes", "Q"], 2,
     f"ERROR: unknown road class 'Q'; valid names (case-insensitive): {CLASSES}"),
    ("study-seeds", CLI + ["study", "--out", "{run}", "--seeds", "abc"], 2,
     "ERROR: --seeds/--speeds: cannot parse 'abc' / None"),
    ("study-distance", CLI + ["study", "--out", "{run}", "--distance", "-1"], 2,
     "ERROR: --distance must be > 0 m, got -1.0"),
    ("study-speeds", CLI + ["study", "--out", "{run}", "--speeds", "0"], 2,
     "ERROR: --speeds must be > 0 km/h, got 0.0"),
    ("study-monte-carlo-n", CLI + ["study", "--out", "{run}", "--monte-carlo", "0"], 2,
     "ERROR: --monte-carlo: give at least 1 scenario, got 0"),
    ("analyze-fleet-empty", CLI + ["analyze", "{d}/empty", "--fleet", "--out", "{d}/report"],
     2, "ERROR: no run found in '{d}/empty' (a run is a `seatstack run` directory or a "
        "rosbag2 MCAP directory)"),
    ("comfort-missing", CLI + ["comfort", "{d}/none.csv"], 2,
     "ERROR: {d}/none.csv: file not found"),
    ("comfort-text", CLI + ["comfort", "{d}/accel_text.csv"], 2,
     "ERROR: {d}/accel_text.csv: line 2: value 'abc' is not a number"),
    ("gains-delta", CLI + ["gains", "--delta", "0"], 2,
     "ERROR: delta must be a finite number > 0, got 0.0"),
    ("gains-y-max", CLI + ["gains", "--y-max", "0", "0.5", "5"], 2,
     "ERROR: y_max_displacement_m must be a finite number > 0, got 0.0"),
    ("analyze-missing", CLI + ["analyze", "{d}/none", "--out", "{d}/report"], 2,
     "ERROR: bag '{d}/none' does not exist"),
    ("bench-duration", CLI + ["bench", "--duration", "1"], 2,
     "ERROR: --duration must be >= 2 s, got 1.0"),
    ("bench-load", CLI + ["bench", "--load", "-1"], 2,
     "ERROR: --load must be >= 0, got -1"),
    ("soak-duration", CLI + ["soak", "--bag", "{run}", "--duration", "0"], 2,
     "ERROR: --duration must be a finite number > 0 s, got 0.0"),
    ("soak-fault-period", CLI + ["soak", "--bag", "{run}", "--fault-period", "-1"], 2,
     "ERROR: --fault-period must be a finite number > 0 s, got -1.0"),
    ("soak-warmup", CLI + ["soak", "--bag", "{run}", "--duration", "20", "--warmup", "30"], 2,
     "ERROR: --warmup (30 s) must be shorter than --duration (20 s)"),
    ("soak-bag-not-empty", CLI + ["soak", "--bag", "{d}/full"], 2,
     "ERROR: bag directory '{d}/full' already exists and is not empty; choose a new --bag "
     "(recorded data is never overwritten)"),
]

#: wrong option syntax, refused by argparse: the same one-line style (cli.py ``_Parser``)
ARGPARSE_CASES = [
    ("run-speed-text", CLI + ["run", "--bag", "{run}", "--speed", "abc"], 2,
     "ERROR: seatstack run: argument --speed: invalid float value: 'abc' "
     "(see `seatstack run --help`)"),
    ("soak-duration-text", CLI + ["soak", "--bag", "{run}", "--duration", "ten"], 2,
     "ERROR: seatstack soak: argument --duration: invalid float value: 'ten' "
     "(see `seatstack soak --help`)"),
    ("run-storage-preset", CLI + ["run", "--bag", "{run}", "--storage-preset", "fast"], 2,
     "ERROR: seatstack run: argument --storage-preset: invalid choice: 'fast' (choose from "
     "'none', 'zstd_fast', 'zstd_default', 'zstd_small') (see `seatstack run --help`)"),
    ("run-unknown-option", CLI + ["run", "--bag", "{run}", "--sped", "50"], 2,
     "ERROR: seatstack: unrecognized arguments: --sped 50 (see `seatstack --help`)"),
    ("no-command", CLI, 2,
     "ERROR: seatstack: the following arguments are required: COMMAND "
     "(see `seatstack --help`)"),
]


def _inputs(d: Path) -> None:
    """The malformed files the cases read."""
    (d / "sim_typo.yaml").write_text("seat_sim:\n  ros__parameters:\n    dration_s: 3.0\n")
    (d / "key.yaml").write_text("lqr_controller:\n  ros__parameters:\n    gain: 2.0\n")
    (d / "node.yaml").write_text("seat_simulator:\n  ros__parameters:\n    rate_hz: 500.0\n")
    (d / "bad.yaml").write_text("seat_sim:\n  ros__parameters:\n    rate_hz: [1, 2\n")
    (d / "type.yaml").write_text("seat_sim:\n  ros__parameters:\n    rate_hz: fast\n")
    (d / "range.yaml").write_text("lqr_controller:\n  ros__parameters:\n"
                                  "    state_timeout_s: 5.0\n")
    (d / "nrp.yaml").write_text("seat_sim:\n  rate_hz: 500.0\n")
    (d / "text.csv").write_text("distance_m,elevation_m\n0,0\n1,abc\n")
    (d / "order.csv").write_text("distance_m,elevation_m\n0,0\n2,0.01\n1,0.02\n")
    (d / "short.csv").write_text("x\n")
    (d / "accel_text.csv").write_text("t,a\n0,abc\n")
    (d / "full").mkdir()
    (d / "full" / "data").write_text("recorded data\n")
    (d / "empty").mkdir()
    (d / "fakebag").mkdir()
    (d / "fakebag" / "fake_0.mcap").write_text("not an mcap file\n")


def _declared(specs) -> str:
    return ", ".join(sorted(s.name for s in specs))


def _run_case(root: Path, case) -> dict:
    cid, argv, _rc, _line = case
    d = root / cid
    d.mkdir()
    _inputs(d)
    run = d / "run"
    args = [a.replace("{d}", str(d)).replace("{run}", str(run)) for a in argv]
    # a generous bound: it catches a hang, not a slow start on a loaded machine
    p = subprocess.run(args, capture_output=True, text=True, timeout=900, cwd=d,
                       env=dict(os.environ))
    return {"rc": p.returncode, "stderr": p.stderr, "stdout": p.stdout, "d": d, "run": run,
            "left": _processes_naming(d)}


def _processes_naming(marker: Path) -> list[str]:
    """Command lines with an argument that is ``marker`` or a path under it."""
    m = str(marker)
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                args = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
            except OSError:
                continue
            if any(a == m or a.startswith(m + "/") or ("=" + m) in a for a in args):
                out.append(" ".join(args))
    return out


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad_inputs")
    cases = CASES + ARGPARSE_CASES
    with ThreadPoolExecutor(max_workers=2) as pool:     # 2 cores
        done = list(pool.map(lambda c: _run_case(root, c), cases))
    return {c[0]: r for c, r in zip(cases, done)}


def _expected(line: str, d: Path) -> str:
    from seat_control.nodes.controller_node import CONTROLLER_PARAMS
    from seat_sim.nodes.sim_node import SIM_PARAMS
    return (line.replace("{d}", str(d)).replace("{sim_declared}", _declared(SIM_PARAMS))
            .replace("{ctl_declared}", _declared(CONTROLLER_PARAMS)))


def test_at_least_25_malformed_inputs_are_covered():
    assert len(CASES) >= 25
    assert len({c[0] for c in CASES + ARGPARSE_CASES}) == len(CASES) + len(ARGPARSE_CASES)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
@pytest.mark.ros
def test_malformed_input_gives_one_exact_error_line(results, case):
    cid, _argv, rc, line = case
    r = results[cid]
    err = [ln for ln in r["stderr"].splitlines() if ln.strip()]
    assert r["rc"] == rc, r["stderr"]
    assert "Traceback" not in r["stderr"]
    assert err == [_expected(line, r["d"])], r["stderr"]
    assert sum(ln.startswith("ERROR:") for ln in err) == 1
    # nothing half-started: no run directory, no process left
    assert not r["run"].exists(), f"{r['run']} was created"
    assert r["left"] == []
    if cid == "analyze-missing":
        assert not (r["d"] / "report").exists(), "--out was created for a missing bag"
    if cid.startswith("run-bag-not-empty") or cid.startswith("soak-bag-not-empty"):
        assert (r["d"] / "full" / "data").read_text() == "recorded data\n"


@pytest.mark.parametrize("case", ARGPARSE_CASES, ids=[c[0] for c in ARGPARSE_CASES])
@pytest.mark.ros
def test_option_syntax_errors_give_one_error_line_too(results, case):
    cid, _argv, rc, line = case
    r = results[cid]
    assert r["rc"] == rc and "Traceback" not in r["stderr"]
    assert [ln for ln in r["stderr"].splitlines() if ln.strip()] == [line], r["stderr"]
    assert not r["run"].exists() and r["left"] == []

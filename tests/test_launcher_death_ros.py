"""When `seatstack run` is SIGKILLed, nothing it started outlives it (launch/processes.py
`die_with_parent`: PR_SET_PDEATHSIG = SIGTERM on every node and on the hardware emulator),
and the graph's bag is closed (SIGTERM is a clean shutdown) or at least recoverable.

Only the launcher is killed, never its process group: the nodes run in their own sessions,
so nothing but the kernel's parent-death signal reaches them. The one timing bound is the
generous 10 s for every process to be gone, which holds by design (the nodes shut down in
~1-2 s on SIGTERM, docs/safety.md).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from seatstack.launch.graph import graph_nodes

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
START_LIMIT_S = 150.0    # the graph's start-up on a loaded 2-core box
GONE_LIMIT_S = 10.0      # every process gone after the launcher's SIGKILL
#: never driven to the end (the launcher is killed ~2 s into the drive); long because the
#: launcher gives up on a drive not finished within DRIVE_S + 30 s of its start, start-up
#: included (seen: 60 s to start the graph while other suites loaded this 2-core box)
DRIVE_S = 120.0


def _processes() -> dict[int, tuple[int, str]]:
    """{pid: (ppid, args)} of every live process (zombies, already dead, left out).

    ``-ww``: without it, ps cuts each line to 80 columns when run under pytest (measured),
    before the run directory in a node's arguments."""
    out = subprocess.run(["ps", "-ww", "-eo", "pid=,ppid=,stat=,args="], capture_output=True,
                         text=True, check=True).stdout
    procs = {}
    for line in out.splitlines():
        parts = line.split(None, 3)
        if len(parts) < 4 or parts[2].startswith("Z"):
            continue
        procs[int(parts[0])] = (int(parts[1]), parts[3])
    return procs


def _leftovers(run_dir: Path, children: dict[int, str]) -> list[str]:
    """Live processes that name the run directory (every node's --params-file) or that are
    one of the launcher's children (the emulator's arguments do not name it)."""
    marker = str(run_dir)
    return [f"{pid} {args}" for pid, (_ppid, args) in _processes().items()
            if marker in args or children.get(pid) == args]


def _wait_for(path: Path, needle: str, launcher: subprocess.Popen, run_dir: Path) -> None:
    deadline = time.monotonic() + START_LIMIT_S
    while time.monotonic() < deadline:
        if path.exists() and needle in path.read_text(errors="replace"):
            return
        if launcher.poll() is not None:
            break
        time.sleep(0.2)
    logs = "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}"
                     for p in [run_dir.parent / "launcher.log",
                               *sorted((run_dir / "logs").glob("*.log"))] if p.exists())
    pytest.fail(f"no {needle!r} in {path.name} within {START_LIMIT_S:.0f} s (launcher rc "
                f"{launcher.poll()}):\n{logs}")


def _kill_everything(pids) -> None:
    """Teardown backstop: kill what a failed test left behind (each node leads its group)."""
    for pid in pids:
        for kill in (os.killpg, os.kill):
            try:
                kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


MCAP_MAGIC = b"\x89MCAP0\r\n"   # an MCAP file ends with it only once its writer closed it


def _closed(bag: Path) -> bool:
    """Whether the bag's writer closed it: final metadata.yaml, every file ends with a footer."""
    files = sorted(bag.glob("*.mcap"))
    if not files or not (bag / "metadata.yaml").exists():
        return False
    for f in files:
        with open(f, "rb") as fh:
            fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
            if fh.read() != MCAP_MAGIC:
                return False
    return True


def _read_bag(bag: Path) -> tuple[dict[str, int], bool]:
    """Message counts per topic of the bag, read with rosbags (an independent reader), after
    `seatstack bag recover` if its writer did not close it; and whether the writer did."""
    from rosbags.highlevel import AnyReader
    closed = _closed(bag)
    if not closed:
        p = subprocess.run([*SEATSTACK, "bag", "recover", str(bag)], capture_output=True,
                           text=True, timeout=120, env=dict(os.environ))
        assert p.returncode == 0, p.stdout + p.stderr
        assert _closed(bag), f"{bag} is not a complete bag after recovery"
    counts: dict[str, int] = {}
    with AnyReader([bag]) as ar:
        for con in ar.connections:
            counts[con.topic] = counts.get(con.topic, 0) + con.msgcount
    return counts, closed


def _check_bags(run_dir: Path) -> dict[str, int]:
    """Both bags of the run (the recorder's graph/, the monitor's comfort/) are closed or
    recoverable; returns the graph bag's counts. Prints which, and any node that did not shut
    down cleanly (not asserted, see below)."""
    counts, closed = _read_bag(run_dir / "graph")
    print(f"graph bag {'closed by the recorder' if closed else 'RECOVERED'}: "
          f"{sum(counts.values())} messages, {counts.get('/seat/state', 0)} states")
    comfort = run_dir / "comfort"
    if comfort.exists():
        c_counts, c_closed = _read_bag(comfort)
        print(f"comfort bag {'closed by the monitor' if c_closed else 'RECOVERED'}: "
              f"{sum(c_counts.values())} messages")
    # Not asserted yet: the parent-death SIGTERM can come more than once (launch/processes.py
    # die_with_parent), and run_nodes raises KeyboardInterrupt on each, so a repeat can cut a
    # node's on_exit short. Assert this once run_nodes ignores repeated signals.
    for log in sorted((run_dir / "logs").glob("*.log")):
        if "Traceback" in log.read_text(errors="replace"):
            print(f"note: traceback in {log.name} (its shutdown was interrupted)")
    return counts


def _sigkill_the_launcher(tmp_path: Path, plant: str) -> tuple[Path, dict[int, str]]:
    run_dir = tmp_path / "run"
    # the plant waits up to 30 s for the rest of the graph by default: too short when other
    # suites load this 2-core box (seen: the controller's first line after 35 s)
    pf = tmp_path / "wait.yaml"
    pf.write_text(f"{'seat_driver' if plant == 'driver' else 'seat_sim'}:\n"
                  "  ros__parameters:\n    wait_for_graph_s: 120.0\n")
    log = open(tmp_path / "launcher.log", "w")
    launcher = subprocess.Popen(
        [*SEATSTACK, "run", "--quiet", "--bag", str(run_dir), "--duration", str(DRIVE_S),
         "--controller", "lqr", "--plant", plant, "--params", str(pf)],
        stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ), start_new_session=True)
    log.close()
    children: dict[int, str] = {}
    try:
        if plant == "driver":
            _wait_for(run_dir / "logs" / "emulator.log", "stepping", launcher, run_dir)
        else:
            _wait_for(run_dir / "logs" / "seat_sim.log", "graph complete: stepping", launcher,
                      run_dir)
        time.sleep(2.0)   # some drive in the bag (not a timing claim)
        children = {pid: args for pid, (ppid, args) in _processes().items()
                    if ppid == launcher.pid}
        expected = len(graph_nodes(plant)) + (1 if plant == "driver" else 0)
        assert len(children) == expected, children
        assert launcher.poll() is None
        os.kill(launcher.pid, signal.SIGKILL)          # the launcher only, not its group
        assert launcher.wait(10) == -signal.SIGKILL

        t_kill = time.monotonic()
        deadline = t_kill + GONE_LIMIT_S
        left = _leftovers(run_dir, children)
        while left and time.monotonic() < deadline:
            time.sleep(0.2)
            left = _leftovers(run_dir, children)
        assert left == [], f"still running {GONE_LIMIT_S:.0f} s after the launcher's SIGKILL"
        print(f"{plant}: all {len(children)} processes gone "
              f"{time.monotonic() - t_kill:.1f} s after the launcher's SIGKILL")   # not asserted
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        _kill_everything(children)
    return run_dir, children


def test_sigkilled_launcher_leaves_no_process_and_a_readable_bag(tmp_path):
    run_dir, children = _sigkill_the_launcher(tmp_path, "sim")
    names = " ".join(children.values())
    for node in graph_nodes("sim"):
        assert node.module in names
    counts = _check_bags(run_dir)
    assert counts.get("/seat/state", 0) > 0, counts
    assert counts.get("/seat/actuator_cmd", 0) > 0, counts


def test_sigkilled_launcher_with_the_driver_stops_the_emulator_too(tmp_path):
    run_dir, children = _sigkill_the_launcher(tmp_path, "driver")
    assert any("seat_hardware.emulator" in a for a in children.values()), children
    # the emulator got SIGTERM (a clean stop: it logs its summary), not a SIGKILL
    assert "summary " in (run_dir / "logs" / "emulator.log").read_text(errors="replace")
    counts = _check_bags(run_dir)
    assert counts.get("/seat/state", 0) > 0, counts


def test_a_child_whose_launcher_died_before_prctl_exits_at_once():
    """The race of die_with_parent: the parent pid captured at Popen is no longer the
    child's parent when prctl has run (here: the preexec function runs in a process that
    is not the captured parent's child), so the child exits instead of running orphaned."""
    code = ("from seatstack.launch.processes import die_with_parent\n"
            "f = die_with_parent()\n"
            "assert f is not None\n"
            "f()\n"
            "print('not reached')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 128 + signal.SIGTERM, p.stdout + p.stderr
    assert "not reached" not in p.stdout

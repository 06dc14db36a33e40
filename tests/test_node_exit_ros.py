"""A node that fails is never reported as a success.

* ``run_nodes`` (seat_common.node): an unexpected exception, in a node's constructor or in a
  callback, prints its traceback and ends the process with code 1 (the hard exit that skips
  the interpreter's finalisation must never turn it into a 0).
* ``seatstack run``: a node other than the plant that exits during the drive, whatever its
  code, ends the run with a one-line error naming it (a lost bridge, recorder or monitor).

Real rclpy processes on the test's isolated domain (conftest.py).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

_NODE = """
import sys
from rclpy.node import Node
from seat_common.node import run_node

class Boom(Node):
    def __init__(self):
        super().__init__("boom")
        if sys.argv[1] == "init":
            raise RuntimeError("kaboom in the constructor")
        self.create_timer(0.05, self.tick)

    def tick(self):
        raise RuntimeError("kaboom in a callback")

run_node(Boom, args=[])
"""


@pytest.mark.parametrize("where", ["init", "callback"])
def test_an_unexpected_exception_ends_the_node_with_code_1_and_its_traceback(where):
    p = subprocess.run([sys.executable, "-c", _NODE, where], capture_output=True, text=True,
                       timeout=120, env=dict(os.environ))
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert "Traceback (most recent call last)" in p.stderr, p.stderr
    text = "the constructor" if where == "init" else "a callback"
    assert p.stderr.strip().splitlines()[-1] == f"RuntimeError: kaboom in {text}", p.stderr


def _pid_of(module: str, marker: str, timeout_s: float) -> int:
    """The pid of the process running ``-m module`` whose command line names ``marker``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                args = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
            except OSError:
                continue
            if module in args and any(marker in a for a in args):
                return int(entry.name)
        time.sleep(0.2)
    raise AssertionError(f"no process -m {module} naming {marker} within {timeout_s} s")


def test_a_node_that_exits_mid_drive_ends_the_run_with_an_error_naming_it(tmp_path):
    """SIGTERM to the bridge alone (it exits 0, cleanly) once the plant steps: the run does
    not carry on as if the live view were still served."""
    run_dir = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "seatstack.cli", "run", "--live",
                          "--live-port", "0", "--quiet", "--no-offline", "--duration", "60",
                          "--bag", str(run_dir)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=dict(os.environ),
                         start_new_session=True)
    try:
        sim_log = run_dir / "logs" / "seat_sim.log"
        deadline = time.monotonic() + 180
        while not (sim_log.exists() and "stepping" in sim_log.read_text(errors="replace")):
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.2)
        os.kill(_pid_of("seat_telemetry.nodes.bridge_node", str(run_dir), 30), signal.SIGTERM)
        _out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("ERROR:")]
    assert lines == [f"ERROR: node foxglove_bridge exited with code 0 during the drive: "
                     f"see {run_dir / 'logs' / 'foxglove_bridge.log'}"], err
    # what the graph recorded until then is kept (the bag is closed, not lost)
    from rosbags.highlevel import AnyReader
    with AnyReader([run_dir / "graph"]) as ar:
        assert any(c.topic == "/seat/state" for c in ar.connections)
        assert sum(1 for _ in ar.messages()) > 0

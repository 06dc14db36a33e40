"""A stranger on the graph's domain forges the controller's commands (tests/stranger.py, a
separate process: u = 0.99, the seat's frame, the stamp of each state it receives, so every
forged command answers a real sample). Real processes, real rclpy and Fast DDS.

Each plant (the simulator; the actuator driver with its emulator; the CANopen driver with
its emulated CiA 402 drive) runs one 5 s lockstep
drive with the stranger and the same drive without it. In lockstep the plant steps once the
answer to its state has arrived, so the drive with the stranger must equal the drive
without it: the plant's own record of every step (/seat/applied: u applied, reason) and the
seat acceleration, and so the ISO 2631 a_w. The plant pins its controller's publisher GID at
bring-up and refuses every other publisher's command, counted as ``foreign_publisher``.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from seat_analysis.extract import load_run
from seat_analysis.summary import uniform_accel
from seat_control.comfort import evaluate

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
STRANGER = [sys.executable, str(Path(__file__).with_name("stranger.py"))]
DRIVE_S = 5
STEPS = DRIVE_S * 1000
FORGED_U = 0.99
#: the node of each plant (``seatstack run --plant``)
PLANT_NODE = {"sim": "seat_sim", "driver": "seat_driver", "canopen": "seat_canopen"}
#: how close an applied u may come to the forged one: the driver reports the device's
#: float32; the CANopen drive the force 0x6074 in per mille of its rated 20 N (0x6076), a
#: step of 0.02 N / ka 650 N = 3.1e-5 in u (0.99 is 32175 per mille exactly)
FORGED_TOL = {"sim": 1e-6, "driver": 1e-6, "canopen": 1.5e-5}


def drive(tmp: Path, plant: str, stranger: bool) -> dict:
    """One lockstep drive, optionally with the stranger joining once the drive runs."""
    d = tmp / f"{plant}_{'stranger' if stranger else 'alone'}"
    d.mkdir()
    launcher = subprocess.Popen(
        [*SEATSTACK, "run", "--quiet", "--no-offline", "--plant", plant, "--lockstep",
         "--no-rt", "--bag", str(d / "run"), "--road", "C", "--speed", "80", "--seed", "2",
         "--duration", str(DRIVE_S)],
        stdout=open(d / "launcher.log", "w"), stderr=subprocess.STDOUT,
        start_new_session=True)
    att = None
    try:
        if stranger:
            att = subprocess.Popen([*STRANGER, "--log", str(d / "stranger.json"),
                                    "--u", str(FORGED_U)],
                                   stdout=open(d / "stranger.log", "w"),
                                   stderr=subprocess.STDOUT, start_new_session=True)
        rc = launcher.wait(timeout=600)
        if att is not None:
            att.send_signal(signal.SIGINT)
            assert att.wait(timeout=30) == 0, (d / "stranger.log").read_text()
        assert rc == 0, (d / "launcher.log").read_text()[-3000:]
    finally:
        for p in (launcher, att):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    run = load_run(d / "run")
    a, missing = uniform_accel(run)
    name = PLANT_NODE[plant]
    return dict(run=run, aw=evaluate(a, 1000.0).aw_rms, missing=missing,
                values=run.last_diagnostic(name)["values"],
                errors=[st["message"] for _t, st in run.diagnostics
                        if st["name"].endswith(name) and st["level"] == 2],
                stranger=json.loads((d / "stranger.json").read_text()) if stranger else None)


@pytest.fixture(scope="module", params=list(PLANT_NODE))
def drives(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(f"stranger_{request.param}")
    return request.param, drive(tmp, request.param, False), drive(tmp, request.param, True)


def test_a_strangers_forged_commands_are_never_applied(drives):
    from seat_common.interfaces import APPLIED_FOREIGN, APPLIED_FRESH
    plant, alone, att = drives
    ra, rs = alone["run"], att["run"]
    s = att["stranger"]
    # the stranger was on the graph and answered (nearly) every state of the drive
    assert s["sent_matched"] >= STEPS // 2, s
    for r in (ra, rs):
        assert len(r.applied_u) == STEPS and alone["missing"] == 0 == att["missing"]
    # the plant's own record: no step applied the forged value, every step applied the
    # controller's answer to its state (fresh), and the same u as the drive without it
    # (the driver reports the device's float32: 0.99 is then 0.99 to 1e-7)
    assert not np.any(np.abs(rs.applied_u - FORGED_U) < FORGED_TOL[plant])
    assert np.all(np.isin(rs.applied_why, (APPLIED_FRESH, APPLIED_FOREIGN)))
    assert np.all(rs.applied_age == 0)
    assert np.array_equal(rs.applied_u, ra.applied_u)
    assert att["aw"] == pytest.approx(alone["aw"], rel=1e-12, abs=1e-12)
    # the refusals are counted: each of the stranger's commands the plant took (all those
    # sent while its reader was matched, less those that arrived after the plant's last
    # take: the stranger answers the last states while the drive ends; 2-7 in the runs,
    # 1 % allowed)
    n = int(att["values"]["foreign_publisher"])
    assert s["sent_matched"] - STEPS // 100 <= n <= s["sent"], (n, s)
    assert np.any(rs.applied_why == APPLIED_FOREIGN)
    assert int(alone["values"]["foreign_publisher"]) == 0
    assert not np.any(ra.applied_why == APPLIED_FOREIGN)
    # the status named the stranger, an ERROR, without loss of control
    assert att["errors"] and all("foreign publisher on seat/actuator_cmd" in m
                                 and "/stranger" in m for m in att["errors"]), att["errors"]
    assert alone["errors"] == []
    print(f"\n{plant}: {n} of the stranger's {s['sent']} commands refused; "
          f"a_w {att['aw']:.6f} (alone {alone['aw']:.6f}) m/s^2")

"""Managed nodes end to end, in real processes: the plant and the controller start
unconfigured when told to (``autostart: false``); ``seatstack lifecycle`` drives them through
the standard lifecycle_msgs services; a configure that cannot design refuses, and so does the
activate after it; while the plant is inactive, its own record (/seat/applied) shows u = 0
with the reason ``inactive`` from the step it reported on. Nothing here depends on timing:
each assertion is on a state the node reports or on the plant's record of every step."""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ros_env
from lifecycle_client import AppliedRecord
from lifecycle_client import transition as _transition

pytestmark = pytest.mark.ros

CLI = [sys.executable, "-m", "seatstack.cli"]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + list(args), capture_output=True, text=True, env=ros_env(),
                          timeout=120)


def _ok(*args: str) -> str:
    p = _cli(*args)
    assert p.returncode == 0, (args, p.stdout, p.stderr)
    return p.stdout.strip()


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    from inject import Graph
    from seatstack.launch.graph import RunOptions
    root = tmp_path_factory.mktemp("lifecycle")
    opt = RunOptions(road="C", speed_kmh=60, controller="lqr", duration_s=600.0, seed=3,
                     rt=False)
    g = Graph(root, opt, overrides={
        "seat_sim": {"autostart": False, "min_subscribers": 0},
        "lqr_controller": {"autostart": False}})
    rec = AppliedRecord()
    from seatstack.commands._graph_client import client
    try:
        with client() as svc:
            rec.svc = svc
            g.start("road")
            g.start("controller")
            g.start("sim")
            yield g, rec
    finally:
        rec.close()
        g.stop_all()


def _status(g, node: str, since_ns: int, pred, timeout_s: float = 30.0) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for s in reversed(g.diag.of(node, since_ns)):
            if pred(s["values"]):
                return s
        time.sleep(0.1)
    raise AssertionError(f"no /diagnostics of {node} matching within {timeout_s} s")


def test_managed_bring_up_refusals_and_an_inactive_plant_applies_zero(graph):
    from seat_common.interfaces import APPLIED_FRESH, APPLIED_INACTIVE
    from seat_control.lqr import PAPER_K
    g, rec = graph
    # both wait, unconfigured; the plant does not step
    assert _ok("lifecycle", "seat_sim", "--timeout", "60") == "/seat_sim: unconfigured"
    assert _transition(rec, "lqr_controller", "configure") == "unconfigured -> inactive"
    assert _transition(rec, "lqr_controller", "cleanup") == "inactive -> unconfigured"

    # a gain that destabilises the seat: configure refused (the reason in the node's log),
    # and the activate after it refused, in one line each
    bad = "[" + ", ".join(f"{-5 * k:.6g}" for k in PAPER_K) + "]"
    _ok("param", "set", "lqr_controller", "K", bad)
    p = _cli("lifecycle", "lqr_controller", "configure")
    assert p.returncode == 2 and p.stderr.strip() == (
        "ERROR: /lqr_controller refused configure in state unconfigured; it is unconfigured "
        "(see its log for the reason)")
    p = _cli("lifecycle", "lqr_controller", "activate")
    assert p.returncode == 2 and p.stderr.strip() == (
        "ERROR: /lqr_controller is unconfigured: activate starts from inactive")
    log = (g.root / "logs" / "controller.log").read_text()
    assert "configure refused in state unconfigured" in log
    assert "gain K does not stabilise the seat" in log

    # a good configuration: designed at configure, answering once active
    _ok("param", "set", "lqr_controller", "K", "[]")
    assert _ok("lifecycle", "lqr_controller", "configure") == \
        "/lqr_controller: unconfigured -> inactive"
    assert _transition(rec, "lqr_controller", "activate") == "inactive -> active"
    assert rec.array().size == 0, "the plant stepped before it was activated"
    assert _transition(rec, "seat_sim", "configure") == "unconfigured -> inactive"
    assert _transition(rec, "seat_sim", "activate") == "inactive -> active"
    # (this process receives a sample of the records: under load a Python subscriber at
    # 1 kHz falls behind, and the plant's writer drops what it has not acknowledged)
    a = rec.wait_for(lambda a: int((a[:, 1] == APPLIED_FRESH).sum()) >= 50, 120,
                     "50 fresh commands applied")
    assert not (a[:, 1] == APPLIED_INACTIVE).any()

    # deactivate the plant: from the step it reports on, every step applies u = 0, reason
    # inactive, while the physics steps on
    t = time.time_ns()
    assert _transition(rec, "seat_sim", "deactivate") == "active -> inactive"
    st = _status(g, "seat_sim", t, lambda v: v.get("lifecycle") == "inactive"
                 and int(v["inactive_from_step"]) > 0)
    first_ns = int(st["values"]["inactive_from_stamp_ns"])     # that step's stamp
    a = rec.wait_for(lambda a: (a[:, 0] >= first_ns).sum() >= 50, 120, "50 inactive steps")
    after = a[:, 0] >= first_ns
    assert (a[after, 1] == APPLIED_INACTIVE).all(), np.unique(a[after, 1])
    assert (a[after, 2] == 0.0).all()
    # and only from there on: the plant records the first step it decided inactive
    assert not (a[a[:, 0] < first_ns, 1] == APPLIED_INACTIVE).any()
    # (this process may not receive every record: a reliable writer with a bounded history
    # drops what a slow reader has not acknowledged; the plant's counters are exact)

    # activate again: the controller's fresh commands apply again
    assert _transition(rec, "seat_sim", "activate") == "inactive -> active"
    n0 = len(a)
    a = rec.wait_for(lambda a: int((a[n0:, 1] == APPLIED_FRESH).sum()) >= 20, 120,
                     "fresh commands after re-activation")
    # its counters: the inactive steps
    sim = _status(g, "seat_sim", t, lambda v: v.get("lifecycle") == "active"
                  and int(v["inactive_steps"]) > 0)["values"]
    assert int(sim["inactive_steps"]) >= int(after.sum())

    # cleanup ends the drive but not the node; configure + activate start a new drive from
    # rest, and the controller's commands apply again
    assert _transition(rec, "seat_sim", "deactivate") == "active -> inactive"
    assert _transition(rec, "seat_sim", "cleanup") == "inactive -> unconfigured"
    sim_log = g.root / "logs" / "sim.log"
    assert sim_log.read_text().count("drive ended by cleanup") == 1
    assert _transition(rec, "seat_sim", "configure") == "unconfigured -> inactive"
    assert _transition(rec, "seat_sim", "activate") == "inactive -> active"
    n0 = len(rec.array())
    rec.wait_for(lambda a: int((a[n0:, 1] == APPLIED_FRESH).sum()) >= 20, 120,
                 "fresh commands in the drive after cleanup")
    assert sim_log.read_text().count("graph complete: stepping") == 2
    assert g.proc("sim").poll() is None, "the plant exited on cleanup"

    # the controller deactivated: it answers no state (its own counters), and says why
    t = time.time_ns()
    assert _transition(rec, "lqr_controller", "deactivate") == "active -> inactive"
    c1 = _status(g, "lqr_controller", t, lambda v: v.get("lifecycle") == "inactive")["values"]
    c2 = _status(g, "lqr_controller", t,
                 lambda v: int(v["states_inactive"]) > int(c1["states_inactive"]) + 500)
    assert c2["values"]["commands"] == c1["commands"]
    assert c2["message"].startswith("lifecycle inactive")

    # shutdown from any state ends in finalized
    assert _ok("lifecycle", "lqr_controller", "shutdown") == \
        "/lqr_controller: inactive -> finalized"
    assert _transition(rec, "seat_sim", "shutdown") == "active -> finalized"

"""The real-time profile (``seatstack run --rt``, ``bench --rt``) reaches the threads it names.

Real node processes; the scheduling policy, priority and CPU set of every thread are read
back from /proc and from ``os.sched_getaffinity`` (the kernel's view), not from the nodes'
own logs. No timing is asserted (that is docs/performance.md).
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from conftest import wait_line

from seatstack.launch.graph import RunOptions, build_params, rt_profile, write_params

pytestmark = pytest.mark.ros

SCHED_FIFO = 1


def _threads(pid: int) -> dict[int, tuple[str, int, int]]:
    """{tid: (name, policy, rt_priority)} of a live process, from /proc/<pid>/task/*/stat."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        rest = stat[stat.rindex(")") + 2:].split()     # fields 3.. of proc(5)
        out[int(tid)] = (name, int(rest[41 - 3]), int(rest[40 - 3]))
    return out


def _fifo_permitted() -> bool:
    try:
        os.sched_setscheduler(0, SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def test_profile_values_and_params_file_precedence(tmp_path):
    sim = build_params(RunOptions(rt=True))["seat_sim"]["ros__parameters"]
    assert sim["rt_priority"] == 80 and sim["rt_middleware_priority"] == 70
    assert sim["rt_executor_priority"] == 60 and sim["lock_memory"] is True
    assert sim["cpu_affinity"] == (os.cpu_count() or 1) - 1
    assert build_params(RunOptions(rt=False))["seat_sim"]["ros__parameters"].get("rt_priority", 0) == 0
    drv = build_params(RunOptions(rt=True, plant="driver"))
    assert drv["seat_driver"]["ros__parameters"]["rt_priority"] == 80
    pf = tmp_path / "p.yaml"
    pf.write_text("lqr_controller:\n  ros__parameters: {rt_priority: 42}\n")
    ctl = build_params(RunOptions(rt=True, params=str(pf)))["lqr_controller"]["ros__parameters"]
    assert ctl["rt_priority"] == 42 and ctl["rt_middleware_priority"] == 70


def test_profile_reaches_the_loop_middleware_and_executor_threads(tmp_path, procs):
    params = build_params(RunOptions(rt=True, duration_s=2.0))
    params["seat_sim"]["ros__parameters"]["wait_for_graph_s"] = 60.0
    pf = write_params(params, tmp_path / "params.yaml")
    common = ["--ros-args", "--params-file", str(pf)]
    nodes = {"seat_sim": procs.python("-m", "seat_sim.nodes.sim_node", *common),
             "lqr_controller": procs.python("-m", "seat_control.nodes.controller_node",
                                            *common)}
    permitted = _fifo_permitted()
    for name, proc in nodes.items():
        want = rt_profile("sim")[name]
        if not permitted:        # not root / no CAP_SYS_NICE: a warning, and the node runs
            wait_line(proc, "not applied (SCHED_FIFO refused", 90)
            assert proc.poll() is None
            continue
        line = wait_line(proc, "real-time settings:", 90)
        assert f"SCHED_FIFO:{want['rt_priority']}" in line, line
        threads = _threads(proc.pid)
        mw = {t: v for t, v in threads.items() if v[0].startswith("dds.")}
        assert mw, f"{name}: no Fast DDS threads in {sorted(v[0] for v in threads.values())}"
        for tid, (tname, policy, prio) in mw.items():
            assert (policy, prio) == (SCHED_FIFO, want["rt_middleware_priority"]), (name, tname)
            assert os.sched_getaffinity(tid) == os.sched_getaffinity(0), (name, tname)
        assert threads[proc.pid][1:] == (SCHED_FIFO, want["rt_executor_priority"]), name
        loop = [t for t, v in threads.items() if v[1:] == (SCHED_FIFO, want["rt_priority"])]
        assert len(loop) == 1, f"{name}: {len(loop)} threads at the loop priority"
        assert os.sched_getaffinity(loop[0]) == {want["cpu_affinity"]}, name


def test_the_graphs_fastdds_profile_loads_without_parser_errors(tmp_path, procs):
    """A profile Fast DDS cannot parse is dropped whole, with an error on stderr: the graph
    would then run on the default transports (every interface) and the default 3 s writer
    heartbeat. Started as `seatstack run` starts its nodes (graph_env)."""
    import time

    from seatstack.launch.processes import graph_env
    env = graph_env(False, int(os.environ["ROS_DOMAIN_ID"]))
    assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).exists()
    log = tmp_path / "controller.log"
    with open(log, "w") as fh:
        ctl = procs.python("-m", "seat_control.nodes.controller_node", env=env, stdout=fh,
                           stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 90
        while "controller lqr: K =" not in log.read_text() and time.monotonic() < deadline:
            assert ctl.poll() is None, log.read_text()[-2000:]
            time.sleep(0.2)
    text = log.read_text()
    assert "controller lqr: K =" in text, text[-2000:]
    assert "XMLPARSER" not in text and "Error parsing" not in text, text[-2000:]



def test_the_readers_of_the_plant_run_their_middleware_under_sched_fifo(tmp_path, procs):
    """The recorder and the comfort monitor read the plant's 1 kHz topics over shared
    memory, whose port lock the plant's publish shares with their receive threads: in the
    real-time profile those threads run under SCHED_FIFO, below the loop processes' (a
    receive thread preempted while it holds the lock stalls the plant loop)."""
    import time

    from seatstack.launch.graph import ANCILLARY_MIDDLEWARE_PRIORITY
    params = build_params(RunOptions(rt=True, duration_s=2.0))
    params["recorder"]["ros__parameters"]["bag_dir"] = str(tmp_path / "bag")
    params["comfort_monitor"]["ros__parameters"]["bag_dir"] = str(tmp_path / "comfort")
    pf = write_params(params, tmp_path / "params.yaml")
    nodes = {}
    for name, module in (("comfort_monitor", "seat_control.nodes.comfort_monitor_node"),
                         ("recorder", "seat_telemetry.nodes.recorder_node")):
        assert params[name]["ros__parameters"]["rt_middleware_priority"] == \
            ANCILLARY_MIDDLEWARE_PRIORITY < params["seat_sim"]["ros__parameters"][
                "rt_middleware_priority"]
        nodes[name] = procs.python("-m", module, "--ros-args", "--params-file", str(pf))
    permitted = _fifo_permitted()
    for name, proc in nodes.items():
        if not permitted:        # not root / no CAP_SYS_NICE: a warning, and the node runs
            wait_line(proc, "not applied (SCHED_FIFO refused", 90)
            assert proc.poll() is None
            continue
        deadline = time.monotonic() + 90
        while True:              # the receive threads exist once the participant does
            mw = {t: v for t, v in _threads(proc.pid).items() if v[0].startswith("dds.")}
            if any(v[0].startswith("dds.shm") for v in mw.values()) and all(
                    v[1] == SCHED_FIFO for v in mw.values()):
                break
            assert proc.poll() is None, proc.stderr.read()[-2000:]
            assert time.monotonic() < deadline, (name, sorted(mw.values()))
            time.sleep(0.2)
        assert {v[1:] for v in mw.values()} == {(SCHED_FIFO, ANCILLARY_MIDDLEWARE_PRIORITY)}

"""Run one graph variant for a fixed time and measure the loop from the plant's own record.

Figures (all from the simulator's per-step record, so both variants are measured the same
way): state and command rates, the step period percentiles and late steps (> 1.5 ms), the
state-to-command latency (rmw receive time of the command at the plant minus the publish
time of the state it answers), missed steps (no fresh command), lost commands (states never
answered), and CPU % / peak RSS per process.

Our graph is started by ``seatstack run``'s own ``launch_graph`` (this process is then the
launcher, as ``seatstack run`` is), and its CPU is read by
:class:`seatstack.launch.cpu.DriveCpuWatch` over the plant's stepping phase: every node
process and the launcher's main thread, in % of one core, beside the targets of the nodes
around the loop (:data:`~seatstack.launch.cpu.TARGETS_PERCENT`). The naive baseline graph is
started process by process and read with psutil from 8 s after its start.

A lockstep drive (``lockstep=True``, ``seatstack bench --lockstep``) is measured by
:func:`lockstep_figures`: its real-time factor (simulated time over the wall time of the
stepping, start-up excluded) and the CPU the whole graph spends per step.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

from seatstack.launch.cpu import TARGETS_PERCENT, DriveCpuWatch
from seatstack.launch.graph import BRIDGE_NODE, NODES, RunOptions, build_params, write_params
from seatstack.launch.processes import ProcessLauncher, graph_env

__all__ = ["run_variant", "stats_from_record", "lockstep_figures", "cpu_hog"]


def _pct(a: np.ndarray) -> dict:
    if a.size == 0:
        return {"p50": None, "p99": None, "p999": None, "max": None}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "p999": float(np.percentile(a, 99.9)), "max": float(a.max())}


def stats_from_record(rec: dict, duration_s: float) -> dict:
    wake = rec["wake_ns"]
    lat = rec["latency_ns"]
    published = wake > 0
    n_pub = int(published.sum())
    w = wake[published]
    period_ms = np.diff(w) * 1e-6
    answered = lat[published] >= 0
    lat_ms = lat[published][answered] * 1e-6
    span_s = (w[-1] - w[0]) * 1e-9 if n_pub > 1 else float("nan")
    steps = int(rec.get("steps", n_pub))
    published_samples = int(rec.get("published", n_pub))
    return {
        "steps": steps,
        # samples published per second (those of an overrun are published late, in a burst)
        "rate_hz": {"state": (published_samples - 1) / span_s if n_pub > 1 else 0.0,
                    "command": (int(answered.sum()) - 1) / span_s if n_pub > 1 else 0.0},
        "period_ms": _pct(period_ms),
        "latency_ms": _pct(lat_ms),
        "late_steps": int((period_ms > 1.5).sum()),
        "missed_steps": int(rec.get("missed_steps", 0)),
        "lost_commands": int(n_pub - answered.sum()),
        "overrun_steps": int(rec.get("overrun_steps", 0)),
        # the clean start: steps among the first START_STEPS not applied fresh
        "start_non_fresh": start_non_fresh(rec),
    }


#: the steps of a drive's start that ``bench --start`` looks at
START_STEPS = 100


def start_non_fresh(rec: dict, n: int = START_STEPS) -> int | None:
    """Steps among the first ``n`` whose applied command was not fresh (reason code other
    than APPLIED_FRESH in the plant's record ``why``); None without that record."""
    from seat_common.interfaces import APPLIED_FRESH
    why = rec.get("why")
    if why is None or why.shape[0] < n or (why[:n] < 0).any():
        return None
    return int((why[:n] != APPLIED_FRESH).sum())


def lockstep_figures(rec: dict, cpu: dict | None, launched_s: float | None = None) -> dict:
    """Figures of a lockstep drive from the plant's record ``rec`` (``wake_ns``: the
    monotonic time [ns] each state k was reached, 0 where none; ``dt_ns``) and the CPU of
    its processes over the stepping window (``cpu``: :func:`_run_ours`'s, whose
    ``window_t_s`` is on the same monotonic clock); ``launched_s``: time.monotonic() when
    the launch began.

    ``real_time_factor`` [-]: simulated seconds per wall second from the first step to the
    last; ``work_ms_per_step``: CPU milliseconds of every process of the graph (the
    launcher's main thread included) per step of the window, in all and per process (the
    window ends when the plant's log says the drive is complete, up to 0.2 s after its last
    step, so the readers' last catch-up counts too); ``startup_s``: from the launch to the
    first step.
    """
    wake = np.asarray(rec["wake_ns"], dtype=np.int64)
    w = wake[wake > 0]
    dt_s = int(rec["dt_ns"]) * 1e-9
    steps = max(len(w) - 1, 0)
    wall_s = (w[-1] - w[0]) * 1e-9 if steps else float("nan")
    out = {"steps": steps, "sim_s": steps * dt_s, "wall_s": wall_s,
           "real_time_factor": steps * dt_s / wall_s if steps and wall_s > 0 else None,
           "startup_s": (w[0] * 1e-9 - launched_s) if len(w) and launched_s else None,
           "work_ms_per_step": None, "work_ms_per_step_by_process": {}}
    win = (cpu or {}).get("window_t_s")
    pct = (cpu or {}).get("percent") or {}
    if win and pct:
        t0, t1 = win
        n = int(np.count_nonzero((w >= t0 * 1e9) & (w <= t1 * 1e9)))
        if n:
            per = {name: v / 100.0 * (t1 - t0) / n * 1e3 for name, v in pct.items()
                   if v is not None}
            out["work_ms_per_step_by_process"] = per
            out["work_ms_per_step"] = sum(per.values())
            out["window_steps"] = n
    return out


def cpu_hog(n: int, seconds: float) -> list[subprocess.Popen]:
    """``n`` bounded busy-loop processes on this machine only (for the overload run)."""
    code = ("import time\nt=time.monotonic()+%f\nx=0\nwhile time.monotonic()<t:\n"
            "    x=(x*7+1)%%1000003\n") % seconds
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]


def run_variant(kind: str, duration_s: float, *, compose: bool = False, rt: bool = False,
                domain_id: int | None = None, workdir: Path | None = None,
                live: bool = False, status: bool = False, controller: str = "lqr",
                extra: dict | None = None, lockstep: bool = False) -> dict:
    """Run ``kind`` ("ours" or "baseline") for ``duration_s`` and return its figures.

    ``live`` (ours only): with the Foxglove bridge and a viewer process subscribed to every
    channel (``python -m seatstack.live.client``); ``out["viewer"]`` holds what it
    received. ``status``: the live status display of ``seatstack run``. ``controller``
    (ours only): the control law of our graph; its node's last /diagnostics values are in
    ``out["controller"]``. ``extra`` (ours only): ``{node: {param: value}}`` on top of the
    defaults, e.g. ``{"recorder": {"storage_preset_profile": "none"}}``. ``lockstep`` (ours
    only): the drive in simulated time; ``out["lockstep"]`` holds :func:`lockstep_figures`."""
    tmp = Path(workdir or tempfile.mkdtemp(prefix=f"seatstack_bench_{kind}_"))
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "logs").mkdir(exist_ok=True)
    timing = tmp / "timing.npz"
    viewer: dict = {}
    launched_s = time.monotonic()
    if kind == "ours":
        usage, cpu = _run_ours(tmp, timing, duration_s, compose, rt, domain_id, live, status,
                               viewer, controller, extra or {}, lockstep)
    else:
        usage, cpu = _run_baseline(tmp, timing, duration_s, domain_id), None
    if not timing.exists():
        logs = "; ".join(f"{p.name}: {_last_error(p)}" for p in sorted((tmp / "logs").glob(
            "*.log")))
        raise RuntimeError(f"{kind}: the plant wrote no timing record ({logs})")
    rec = dict(np.load(timing))
    out = stats_from_record(rec, duration_s)
    out["processes"] = usage
    if cpu is not None:
        out["cpu"] = cpu
    if live:
        out["viewer"] = viewer
    if kind == "ours":
        out["controller"] = _controller_diagnostics(tmp)
    if lockstep:
        out["lockstep"] = lockstep_figures(rec, cpu, launched_s)
    out["workdir"] = str(tmp)
    return out


def _controller_diagnostics(run_dir: Path) -> dict:
    """The controller node's last full /diagnostics values in the run's bag ({} if none):
    the last periodic status (a stale-state report at the end of the drive carries only the
    counters)."""
    from seat_analysis.extract import load_run
    try:
        sts = [st["values"] for _t, st in load_run(run_dir).diagnostics
               if "lqr_controller" in st["name"]]
    except Exception:  # noqa: BLE001  (a bench figure, not a result: report what there is)
        return {}
    full = [v for v in sts if "controller" in v]
    return dict((full or sts or [{}])[-1])


def _last_error(log: Path) -> str:
    lines = log.read_text(errors="replace").strip().splitlines()
    err = [ln for ln in lines if ln.startswith("ERROR:")]
    return (err or lines or [""])[-1]


#: Node module -> name, for finding the node processes of a launcher.
MODULES = {n.module: n.name for n in NODES} | {"seatstack.nodes.composed": "composed",
                                               BRIDGE_NODE.module: BRIDGE_NODE.name,
                                               "seatstack.live.client": "viewer"}


def _run_ours(tmp: Path, timing: Path, duration_s: float, compose: bool, rt: bool,
              domain_id: int | None, live: bool = False, status: bool = False,
              viewer_out: dict | None = None, controller: str = "lqr",
              extra: dict | None = None, lockstep: bool = False) -> tuple[dict, dict]:
    """Our graph exactly as ``seatstack run`` starts it (its ``launch_graph``), with the
    plant's timing record on; CPU of every process over the stepping window."""
    import json
    import threading

    from seatstack.commands.run import launch_graph
    from seatstack.launch.processes import die_with_parent
    opt = RunOptions(road="B", speed_kmh=100.0, controller=controller, duration_s=duration_s,
                     rt=rt, extra={**(extra or {}),
                                   "seat_sim": {**(extra or {}).get("seat_sim", {}),
                                                "timing_file": str(timing)}}, live=live,
                     live_port=0, lockstep=lockstep)
    viewers: list[subprocess.Popen] = []

    def connect(url: str) -> None:
        # a viewer in its own process, as the Foxglove app is: subscribed to every channel
        viewers.append(subprocess.Popen(
            [sys.executable, "-m", "seatstack.live.client", url], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, start_new_session=True,
            preexec_fn=die_with_parent()))
    log = tmp / "logs" / ("composed.log" if compose else "seat_sim.log")
    watch = DriveCpuWatch(os.getpid(), log, MODULES, launcher_tid=threading.get_native_id())
    watch.start()
    try:
        launch_graph(opt, tmp, compose=compose, domain_id=domain_id, progress=False,
                     extra_wait_s=duration_s + 120.0, status=status, on_live=connect)
    finally:
        watch.stop.set()
        watch.join(30.0)
        for v in viewers:                     # it ends when the bridge closes
            try:
                out, err = v.communicate(timeout=30)
                if v.returncode != 0:
                    raise RuntimeError(f"the viewer exited with code {v.returncode}: "
                                       f"{(err or '').strip().splitlines()[-1:]}")
                if viewer_out is not None:
                    viewer_out.update(json.loads(out or "{}"))
            except subprocess.TimeoutExpired:
                v.kill()
                v.wait()
                raise RuntimeError("the viewer did not end with the bridge") from None
    usage = {n: {"cpu_percent": watch.cpu_percent.get(n), "rss_mb": watch.rss_mb.get(n, 0.0)}
             for n in watch.pids}
    cpu = {"window_s": watch.window_s, "window_t_s": watch.window_t_s,
           "percent": dict(watch.cpu_percent), "work_percent": dict(watch.work_percent),
           "target_percent": {n: TARGETS_PERCENT.get(n) for n in watch.pids}}
    return usage, cpu


def _run_baseline(tmp: Path, timing: Path, duration_s: float,
                  domain_id: int | None) -> dict:
    opt = RunOptions(road="B", speed_kmh=100.0, controller="lqr", duration_s=duration_s,
                     rt=False)
    params = build_params(opt)
    params["recorder"]["ros__parameters"]["bag_dir"] = str(tmp / "graph")
    params["comfort_monitor"]["ros__parameters"]["bag_dir"] = str(tmp / "comfort")
    params["seat_sim"]["ros__parameters"]["timing_file"] = str(timing)
    pf = write_params(params, tmp / "params.yaml")
    launcher = ProcessLauncher(pf, tmp / "logs", env=graph_env(False, domain_id))
    procs = {}
    try:
        # the naive plant and controller replace ours; road, monitor, recorder are the same
        for n in NODES:
            if n.name in ("seat_sim", "lqr_controller"):
                continue
            procs[n.name] = launcher.start(n.name, n.module)
        procs["lqr_controller"] = _start_naive(launcher, "controller", duration_s, timing)
        time.sleep(1.0)
        procs["seat_sim"] = _start_naive(launcher, "sim", duration_s, timing)
        return _watch(procs, procs["seat_sim"], duration_s + 60.0)
    finally:
        names = [p.name for p in launcher.procs]
        launcher.stop([n for n in names if n not in ("recorder", "comfort_monitor")])
        time.sleep(0.3)
        launcher.stop()


def _start_naive(launcher: ProcessLauncher, role: str, duration_s: float, timing: Path):
    args = [sys.executable, "-m", "seatstack.bench.naive", role, str(duration_s), str(timing)]
    log = open(launcher.log_dir / f"naive_{role}.log", "w")
    p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=launcher.env,
                         start_new_session=True)
    from seatstack.launch.processes import NodeProcess
    proc = NodeProcess(f"naive_{role}", p, launcher.log_dir / f"naive_{role}.log")
    launcher.procs.append(proc)
    return proc


def _watch(procs: dict, main, limit_s: float) -> dict:
    ps = {}
    for name, p in procs.items():
        try:
            ps[name] = psutil.Process(p.popen.pid)
        except psutil.NoSuchProcess:
            pass
    first: dict[str, float] = {}
    last: dict[str, tuple[float, float]] = {}
    rss: dict[str, float] = {name: 0.0 for name in ps}
    t0 = time.monotonic()
    while main.alive and time.monotonic() - t0 < limit_s:
        for name, pr in ps.items():
            try:
                ct = pr.cpu_times()
                cpu = ct.user + ct.system
                now = time.monotonic()
                if name not in first and now - t0 > 8.0:   # skip start-up (imports, JIT)
                    first[name] = cpu
                    last[name] = (cpu, now)
                    first[name + "@"] = now
                elif name in first:
                    last[name] = (cpu, now)
                rss[name] = max(rss[name], pr.memory_info().rss / 2**20)
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.5)
    usage = {}
    for name in ps:
        if name in first and name in last and last[name][1] > first[name + "@"]:
            cpu_pct = 100 * (last[name][0] - first[name]) / (last[name][1] - first[name + "@"])
        else:
            cpu_pct = None
        usage[name] = {"cpu_percent": cpu_pct, "rss_mb": rss[name]}
    return usage

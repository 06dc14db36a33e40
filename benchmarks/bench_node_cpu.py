"""CPU of each node process (and of the launcher) during real ``seatstack run`` drives.

Run:  .venv/bin/python benchmarks/bench_node_cpu.py [--duration 20] [--repeats 1]
      [--cli] [--results DIR] [-- <extra seatstack run options, e.g. --no-rt or --compose>]

Each drive runs the graph the way ``seatstack run`` does: this process calls its
``launch_graph`` (and is then the launcher; its main thread is measured), or with ``--cli``
it starts ``seatstack run --quiet --no-offline`` as a subprocess (whose own limit of drive +
30 s can be too short on a loaded machine). :class:`seatstack.launch.cpu.DriveCpuWatch`
reads each node's CPU time (``utime + stime``, every thread) 1 s after the plant's
``graph complete: stepping`` and at its ``drive complete``, and again as each node exits.
Printed, in % of one core over the stepping window: ``window`` (what the node used during
the drive) / ``work`` (everything it did from the first reading until it exited, per second
of the window; larger when a starved node caught up after the drive). CPU seconds per
drive second, not latency: robust on a machine shared with other jobs. No test asserts on
these numbers. They are written to ``benchmarks/results/bench_node_cpu.json`` and ``.md``
(seat_common.results; with extra options in the name, e.g. ``bench_node_cpu_no-rt``).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from seatstack.launch.cpu import TARGETS_PERCENT, DriveCpuWatch
from seatstack.bench.plants import PLANT_MODULES
from seatstack.launch.graph import CANOPEN_NODE, DRIVER_NODE, NODES

MODULES = {**{n.module: n.name for n in NODES}, **PLANT_MODULES,
           "seatstack.nodes.composed": "composed"}
#: the extra ``seatstack run`` options the in-process drive honours (others need --cli)
IN_PROCESS_OPTIONS = ("--no-rt", "--compose")


def plant_log(run_dir: Path, extra: list[str]) -> Path:
    """The log in which the plant says ``graph complete: stepping``."""
    if "--compose" in extra:
        return run_dir / "logs" / "composed.log"
    plant = extra[extra.index("--plant") + 1] if "--plant" in extra[:-1] else "sim"
    name = {"driver": DRIVER_NODE.name, "canopen": CANOPEN_NODE.name}.get(plant, "seat_sim")
    return run_dir / "logs" / f"{name}.log"


def one_drive(duration_s: float, extra: list[str], domain_id: int, cli: bool) -> dict:
    """One drive; returns the watch's figures and the run directory."""
    run_dir = Path(tempfile.mkdtemp(prefix="seatstack_cpu_")) / "run"
    compose = "--compose" in extra
    log = plant_log(run_dir, extra)
    if cli:
        exe = Path(sys.executable).with_name("seatstack")
        proc = subprocess.Popen(
            [str(exe), "run", "--quiet", "--no-offline", "--duration", str(duration_s),
             "--bag", str(run_dir), "--domain-id", str(domain_id)] + extra,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=tempfile.gettempdir())
        watch = DriveCpuWatch(proc.pid, log, MODULES)
        watch.start()
        out = proc.communicate()[0]
        watch.stop.set()
        watch.join(30)
        if proc.returncode != 0:
            raise RuntimeError(f"seatstack run exited {proc.returncode}: {out[-2000:]}")
    else:
        from seatstack.commands.run import launch_graph, prepare_run_dir
        from seatstack.launch.graph import RunOptions
        opt = RunOptions(road="B", speed_kmh=100.0, controller="lqr", duration_s=duration_s,
                         rt="--no-rt" not in extra)
        prepare_run_dir(str(run_dir), opt)
        watch = DriveCpuWatch(os.getpid(), log, MODULES,
                              launcher_tid=threading.get_native_id())
        watch.start()
        try:
            launch_graph(opt, run_dir, compose=compose, domain_id=domain_id, progress=False,
                         extra_wait_s=600.0)
        finally:
            watch.stop.set()
            watch.join(30)
    if watch.window_s is None:
        raise RuntimeError(f"no stepping window measured; see {run_dir / 'logs'}")
    return {"cpu_percent": watch.cpu_percent, "work_percent": watch.work_percent,
            "window_s": watch.window_s, "run_dir": str(run_dir)}


def results_name(extra: list[str], cli: bool = False) -> str:
    """``bench_node_cpu``, with the extra ``seatstack run`` options (and ``--cli``) in it."""
    # (a file, such as a params file, by its stem: the name must not depend on where it is)
    parts = [re.sub(r"[^a-z0-9.-]+", "-", (Path(e).stem if "/" in e else e).lower()).strip("-")
             for e in extra]
    parts += ["cli"] if cli else []
    return "_".join(["bench_node_cpu", *[p for p in parts if p]])


def results_rows(runs: list[dict]) -> list[dict]:
    """One row per process: its CPU in each run [% of one core over the stepping window],
    its work in each run (until it exited) and its target."""
    names = list(runs[0]["cpu_percent"])
    names += [n for r in runs[1:] for n in r["cpu_percent"] if n not in names]
    one = len(runs) == 1
    rows = []
    for name in names:
        row = {"process": name}
        for i, r in enumerate(runs, 1):
            row["CPU [%]" if one else f"CPU run {i} [%]"] = _num(r["cpu_percent"].get(name))
            row["work [%]" if one else f"work run {i} [%]"] = _num(r["work_percent"].get(name))
        t = TARGETS_PERCENT.get(name)
        row["target [%]"] = "" if t is None else f"<= {t:g}"
        rows.append(row)
    return rows


def _num(v):
    return "-" if v is None else v


def write(runs: list[dict], duration_s: float, extra: list[str], cli: bool,
          out_dir=None, argv=None, commit_id=None):
    """The drives' figures as JSON and a Markdown table (seat_common.results)."""
    from seat_common.results import write_results
    figures = {"duration_s": duration_s, "extra": list(extra), "cli": cli,
               "runs": [{k: v for k, v in r.items() if k != "run_dir"} for r in runs]}
    title = (f"CPU of each node process, {len(runs)} drive{'s' if len(runs) > 1 else ''} of "
             f"{duration_s:g} s (B road, 100 km/h, LQR){' ' + ' '.join(extra) if extra else ''}")
    return write_results(
        results_name(extra, cli), figures, results_rows(runs), title=title, out_dir=out_dir,
        argv=argv, commit_id=commit_id,
        notes="CPU: % of one core (every thread) from 1 s after the plant starts stepping to "
              "the end of the drive. Work: everything the node did from the first reading "
              "until it exited, per second of that window (larger when a starved node "
              "caught up after the drive). launcher: the launcher's main thread.")


def _f(v) -> str:
    return "    ?" if v is None else f"{v:5.1f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--cli", action="store_true", help="run `seatstack run` as a subprocess")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--results", default=None, metavar="DIR",
                    help="where the JSON and Markdown of the figures go [benchmarks/results]")
    ap.add_argument("--domain-id", type=int, default=10 + os.getpid() % 90,
                    help="ROS_DOMAIN_ID of the drives (default: from the pid, so another "
                         "graph on this machine does not cross-talk)")
    ap.add_argument("extra", nargs="*", help="extra `seatstack run` options (after --)")
    args = ap.parse_args(argv)
    ignored = [e for e in args.extra if e.startswith("-") and e not in IN_PROCESS_OPTIONS]
    if ignored and not args.cli:
        ap.error(f"the in-process drive honours only {', '.join(IN_PROCESS_OPTIONS)}; "
                 f"add --cli for {' '.join(ignored)}")
    runs = [one_drive(args.duration, list(args.extra), args.domain_id, args.cli)
            for _ in range(args.repeats)]
    paths = write(runs, args.duration, list(args.extra), args.cli, out_dir=args.results,
                  argv=sys.argv if argv is None else ["bench_node_cpu.py", *argv])
    if args.json:
        print(json.dumps(runs, indent=1))
        return 0
    print(f"{'seatstack run' if args.cli else 'launch_graph'} --duration {args.duration:g} "
          f"{' '.join(args.extra)}: % of one core ({os.cpu_count()} CPUs), window / work")
    for name in runs[0]["cpu_percent"]:
        txt = "  ".join(_f(r["cpu_percent"].get(name)) + " /" + _f(r["work_percent"].get(name))
                        for r in runs)
        t = TARGETS_PERCENT.get(name)
        print(f"  {name:<16}{txt}   {'' if t is None else f'target <= {t:g} %'}")
    for r in runs:
        print(f"  window {r['window_s']:.1f} s; {r['run_dir']}")
    print("results: " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())

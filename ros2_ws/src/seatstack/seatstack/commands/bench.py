"""``seatstack bench``: the whole graph for ``--duration`` s, then the naive baseline graph
for the same time, measured the same way; figures side by side with ratios. Our graph is
started by ``seatstack run``'s own launcher code, and the CPU of each of its processes (the
launcher included) is printed beside its target. The figures are also written as JSON and a
Markdown table into ``benchmarks/results/`` (:func:`write_loop_results`: ``bench_loop``, or
a name that says the mode, such as ``bench_loop_compose``).

``--lockstep``: a lockstep drive of ``--duration`` s of simulated time instead (with the LQR,
and with ``--controller`` beside it), no baseline: its real-time factor (simulated s per wall
s of the stepping, start-up excluded) and the CPU of the whole graph per step, printed and
written as JSON and a Markdown table into ``benchmarks/results/``
(:func:`write_lockstep_results`)."""
from __future__ import annotations

import json
import math
from pathlib import Path

from seatstack.errors import SeatstackError
from seatstack.commands._controllers import ControllerOption

__all__ = ["add_parser", "run"]

TARGETS = {"latency_ms.p50": 0.25, "latency_ms.p99": 1.0}
#: targets given as a fraction of the drive's steps (at most 1 in 10 000)
STEP_TARGETS = {"late_steps": 1e-4, "missed_steps": 1e-4}
#: the command rate's target: 1000 Hz within 0.2 %
RATE_TARGET_HZ = 998.0


def add_parser(p) -> None:
    p.add_argument("--duration", type=float, default=30.0, help="seconds per graph [30]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--compose", action="store_true", help="our graph in one process")
    rt = p.add_mutually_exclusive_group()
    rt.add_argument("--rt", dest="rt", action="store_true", default=True,
                    help="the real-time profile of `seatstack run` for our graph, on by "
                         "default where permitted (docs/performance.md)")
    rt.add_argument("--no-rt", dest="rt", action="store_false",
                    help="normal scheduling for our graph too")
    p.add_argument("--load", type=int, default=0,
                   help="run N bounded CPU-hog processes beside both graphs (overload test)")
    p.add_argument("--no-baseline", action="store_true", help="skip the naive baseline graph")
    p.add_argument("--live", action="store_true",
                   help="also run our graph with the Foxglove bridge and a viewer process "
                        "subscribed to every channel, and print the two side by side "
                        "(docs/performance.md, 'The live view')")
    p.add_argument("--controller", default="lqr", metavar="NAME", action=ControllerOption,
                   help_text="also run our graph with this controller ({names}) and print it "
                             "beside the LQR run of the same bench, with the MPC's solve "
                             "times (docs/performance.md, 'The MPC in the loop') [lqr: only "
                             "the LQR]")
    p.add_argument("--lockstep", action="store_true",
                   help="a lockstep drive of --duration s of simulated time instead, no "
                        "baseline: its real-time factor and CPU per step, also written to "
                        "--results (docs/performance.md)")
    p.add_argument("--start", type=int, default=0, metavar="N",
                   help="the clean start instead: N real-time drives of 2 s per controller "
                        "(and the LQR on the Kalman estimate); the plant's record of its first "
                        "100 steps: how many were not fresh. Also written to --results")
    p.add_argument("--results", default=None, metavar="DIR",
                   help="where the JSON and Markdown of the figures go [benchmarks/results]")
    p.add_argument("--plant", default="sim", choices=("sim", "canopen"),
                   help="canopen: the 1 kHz loop over the CAN bus (CANopen driver, hub, "
                        "emulated drive) beside the UDP driver and the simulator in the same "
                        "run, no baseline; written to --results (docs/performance.md) [sim]")
    p.add_argument("--quiet", action="store_true", help="no status display")
    p.add_argument("--domain-id", type=int, default=None)


def _run_plants(args) -> int:
    from seatstack.bench.plants import run_plants
    res = run_plants(args.duration, args.rt, args.domain_id, args.results)
    if args.json:
        print(json.dumps(res))
        return 0
    cols = list(res["table"][0])
    print(" | ".join(cols))
    for row in res["table"]:
        print(" | ".join("-" if row[c] is None else
                         (f"{row[c]:.3f}" if isinstance(row[c], float) else str(row[c]))
                         for c in cols))
    return 0


def _get(d: dict, path: str):
    for k in path.split("."):
        d = d.get(k) if isinstance(d, dict) else None
    return d


def run(args) -> int:
    if not (math.isfinite(args.duration) and args.duration >= 2):
        raise SeatstackError(f"--duration must be >= 2 s, got {args.duration!r}")
    if args.load < 0:
        raise SeatstackError(f"--load must be >= 0, got {args.load}")
    from seat_control.controllers import CONTROLLERS
    if args.controller not in CONTROLLERS:
        raise SeatstackError(f"--controller must be one of {', '.join(CONTROLLERS)}, got "
                             f"{args.controller!r}")
    if args.plant == "canopen":
        if args.lockstep or args.live or args.compose or args.load or args.start:
            raise SeatstackError("--plant canopen runs the plants in real time, one after "
                                 "the other: without --lockstep, --live, --compose, --load "
                                 "and --start")
        return _run_plants(args)
    if args.start < 0:
        raise SeatstackError(f"--start must be >= 0 drives, got {args.start}")
    if args.start:
        if args.lockstep or args.live or args.compose:
            raise SeatstackError("--start measures real-time drives as `seatstack run` starts "
                                 "them: without --lockstep, --live and --compose")
        return _run_start(args)
    if args.lockstep:
        if args.live or args.compose:
            raise SeatstackError("--lockstep measures the drive as `seatstack run --lockstep` "
                                 "starts it: without --live and --compose")
        return _run_lockstep(args)
    from seatstack.bench.runner import cpu_hog, run_variant
    hogs = cpu_hog(args.load, 3 * args.duration + 120) if args.load else []
    try:
        status = not args.json and not args.quiet
        ours = run_variant("ours", args.duration, compose=args.compose, rt=args.rt,
                           domain_id=args.domain_id, status=status)
        live = None if not args.live else run_variant(
            "ours", args.duration, compose=args.compose, rt=args.rt, domain_id=args.domain_id,
            live=True, status=status)
        other = None if args.controller == "lqr" else run_variant(
            "ours", args.duration, compose=args.compose, rt=args.rt, domain_id=args.domain_id,
            status=status, controller=args.controller)
        base = None if args.no_baseline else run_variant("baseline", args.duration,
                                                         domain_id=args.domain_id)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    result = dict(ours)
    result["mode"] = {"compose": args.compose, "rt": args.rt, "load": args.load,
                      "duration_s": args.duration}
    result["mode"]["live"] = args.live
    result["baseline"] = base
    result["live"] = live
    result["mode"]["controller"] = args.controller
    result["mode"]["no_baseline"] = args.no_baseline
    result["other_controller"] = other
    paths = write_loop_results(result, args.results)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    _print(result)
    print("results: " + ", ".join(str(p) for p in paths))
    if live is not None:
        _print_live(result, live)
    if other is not None:
        _print_controller(result, other, args.controller)
    return 0


def _run_lockstep(args) -> int:
    """``--lockstep``: the LQR drive, and the ``--controller`` one beside it."""
    from seatstack.bench.runner import cpu_hog, run_variant
    names = ["lqr"] + ([args.controller] if args.controller != "lqr" else [])
    hogs = cpu_hog(args.load, len(names) * (20 * args.duration + 120)) if args.load else []
    runs = {}
    try:
        for name in names:
            runs[name] = run_variant("ours", args.duration, rt=args.rt,
                                     domain_id=args.domain_id, lockstep=True, controller=name,
                                     status=not args.json and not args.quiet)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    # the real-time profile is off in lockstep (launch.graph.build_params)
    result = {"mode": {"lockstep": True, "rt": False, "load": args.load,
                       "duration_s": args.duration},
              "drives": {n: _lockstep_summary(r) for n, r in runs.items()}}
    paths = write_lockstep_results(result, args.results)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    from seat_common.results import markdown_table
    print(lockstep_title(result))
    print(markdown_table(lockstep_rows(result)))
    print("results: " + ", ".join(str(p) for p in paths))
    return 0


#: the drives of ``--start``: every controller that acts, and the LQR on the estimate
START_DRIVE_S = 2.0


def _start_variants() -> list[tuple[str, str, dict]]:
    from seat_control.controllers import CONTROLLERS
    out = [(n, n, {}) for n in CONTROLLERS if n != "passive"]
    return out + [("lqr+kalman", "lqr", {"lqr_controller": {"estimator": "kalman"}})]


def _run_start(args) -> int:
    """``--start N``: N real-time drives per controller; non-fresh steps among the first
    100 of each, from the plant's own record (bench.runner.start_non_fresh)."""
    from rich.progress import Progress

    from seat_common.results import markdown_table, write_results
    from seatstack.bench.runner import START_STEPS, run_variant
    variants = _start_variants()
    drives: dict[str, list[int | None]] = {}
    with Progress(disable=args.json or args.quiet) as bar:
        task = bar.add_task("clean-start drives", total=args.start * len(variants))
        for label, ctl, extra in variants:
            drives[label] = []
            for _ in range(args.start):
                r = run_variant("ours", START_DRIVE_S, rt=args.rt, domain_id=args.domain_id,
                                controller=ctl, extra=extra)
                drives[label].append(r["start_non_fresh"])
                bar.advance(task)
    result = {"mode": {"rt": args.rt, "drives_per_controller": args.start,
                       "drive_s": START_DRIVE_S, "first_steps": START_STEPS},
              "non_fresh": drives}
    rows = [{"controller": n, "drives": len(v),
             "drives with 0 non-fresh": sum(1 for x in v if x == 0),
             "max non-fresh": max((x for x in v if x is not None), default="-"),
             "mean non-fresh": (round(sum(x for x in v if x is not None)
                                      / max(1, sum(x is not None for x in v)), 2))}
            for n, v in drives.items()]
    title = (f"Clean start: non-fresh steps among the first {START_STEPS} of "
             f"{args.start} real-time drives per controller"
             f"{', real-time settings' if args.rt else ''}")
    paths = write_results("bench_start", result, rows, title=title, out_dir=args.results,
                          notes="A step is non-fresh when the plant applied a held or passive "
                                "command, by its own record (/seat/applied reason codes).")
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(title)
    print(markdown_table(rows))
    print("results: " + ", ".join(str(p) for p in paths))
    return 0


def _lockstep_summary(r: dict) -> dict:
    """The figures of one lockstep drive worth keeping (bench.runner.lockstep_figures, the
    commands answered, the MPC's solve times)."""
    ls = dict(r["lockstep"])
    ls["missed_steps"] = r.get("missed_steps")
    ls["lost_commands"] = r.get("lost_commands")
    ls["latency_ms"] = r.get("latency_ms")
    c = r.get("controller") or {}
    ls["controller"] = {k: c[k] for k in c if k.startswith("mpc_")}
    return ls


def lockstep_title(result: dict) -> str:
    """The heading of ``--lockstep``'s table: the drives and how they ran."""
    m = result["mode"]
    return (f"Lockstep drives of {m['duration_s']:g} s (simulated), normal scheduling"
            f"{', ' + str(m['load']) + ' CPU hogs' if m['load'] else ''}")


def lockstep_rows(result: dict) -> list[dict]:
    """``--lockstep``'s figures as table rows: one per figure, a column per drive."""
    drives = result["drives"]
    rows = [("steps", "steps"), ("wall time of the stepping [s]", "wall_s"),
            ("real-time factor [-]", "real_time_factor"),
            ("work per step [ms CPU]", "work_ms_per_step"), ("start-up [s]", "startup_s"),
            ("missed steps", "missed_steps")]
    def cell(v):
        return "-" if v is None else v
    out = [{"figure": label, **{n: cell(d.get(key)) for n, d in drives.items()}}
           for label, key in rows]
    procs: list[str] = []
    for d in drives.values():
        procs += [p for p in d["work_ms_per_step_by_process"] if p not in procs]
    out += [{"figure": f"{p} [ms CPU per step]",
             **{n: cell(d["work_ms_per_step_by_process"].get(p)) for n, d in drives.items()}}
            for p in procs]
    return out


def write_lockstep_results(result: dict, where: str | None = None,
                           commit_id: str | None = None) -> tuple[Path, Path]:
    """``result`` as ``bench_lockstep.json`` and ``.md`` (seat_common.results: the commit,
    the machine and the date with it) in ``where`` (default: benchmarks/results), over the
    last run's (git keeps the history); returns the two paths."""
    from seat_common.results import write_results
    return write_results(
        "bench_lockstep", result, lockstep_rows(result), title=lockstep_title(result),
        out_dir=where, commit_id=commit_id,
        notes="Real-time factor: simulated seconds per wall second from the first step to "
              "the last (start-up excluded). Work per step: CPU of every process of the "
              "graph over the stepping window, per step.")


def loop_results_name(mode: dict) -> str:
    """The stem of the real-time bench's result files: ``bench_loop``, with the non-default
    options in its name (``_compose``, ``_no-rt``, ``_load2``, ``_live``, ``_mpc``,
    ``_no-baseline``), so a variant never overwrites the default's figures."""
    name = "bench_loop"
    name += "_compose" if mode.get("compose") else ""
    name += "" if mode.get("rt", True) else "_no-rt"
    name += f"_load{mode['load']}" if mode.get("load") else ""
    name += "_live" if mode.get("live") else ""
    c = mode.get("controller", "lqr")
    name += "" if c == "lqr" else f"_{c}"
    name += "_no-baseline" if mode.get("no_baseline") else ""
    return name


def loop_title(result: dict) -> str:
    """The heading of the real-time bench's table."""
    m = result["mode"]
    return (f"The 1 kHz loop, {m['duration_s']:g} s per graph"
            f"{', composed' if m.get('compose') else ''}"
            f"{', real-time profile' if m.get('rt') else ', normal scheduling'}"
            f"{', ' + str(m['load']) + ' CPU hogs' if m.get('load') else ''}")


def _target(path: str, steps) -> str:
    if path in TARGETS:
        return f"<= {TARGETS[path]:g}"
    if path in STEP_TARGETS and isinstance(steps, int):
        return f"<= {STEP_TARGETS[path] * steps:g}"
    if path == "rate_hz.command":
        return f">= {RATE_TARGET_HZ:g}"
    return ""


def loop_rows(result: dict) -> list[dict]:
    """The real-time bench's figures as table rows: one per figure; columns ``ours``,
    ``baseline`` and their ratio, the target, and a column per extra run (``viewer`` for
    ``--live``, the ``--controller`` name); then CPU [% of a core over the stepping window]
    and peak RSS [MB] per process."""
    base = result.get("baseline") or {}
    extra = {}
    if result.get("live"):
        extra["viewer"] = result["live"]
    if result.get("other_controller"):
        extra[result["mode"].get("controller", "other")] = result["other_controller"]
    paths = [("rate state [Hz]", "rate_hz.state"), ("rate command [Hz]", "rate_hz.command")]
    for k in ("period_ms", "latency_ms"):
        for q in ("p50", "p99", "p999", "max"):
            paths.append((f"{k.split('_')[0]} {q} [ms]", f"{k}.{q}"))
    paths += [("steps", "steps"), ("late steps (> 1.5 ms)", "late_steps"),
              ("missed steps", "missed_steps"), ("lost commands", "lost_commands")]
    def cell(v):
        return "-" if v is None else v
    rows = []
    for label, path in paths:
        a, b = _get(result, path), _get(base, path) if base else None
        ratio = a / b if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b \
            else None
        rows.append({"figure": label, "ours": cell(a), "baseline": cell(b),
                     "ours/baseline": cell(ratio),
                     **{n: cell(_get(r, path)) for n, r in extra.items()},
                     "target": _target(path, result.get("steps"))})
    procs = list(result.get("processes") or {})
    procs += [n for n in (base.get("processes") or {}) if n not in procs]
    for n in procs:
        for label, key in (("CPU", "cpu_percent"), ("RSS", "rss_mb")):
            a = ((result.get("processes") or {}).get(n) or {}).get(key)
            b = ((base.get("processes") or {}).get(n) or {}).get(key)
            t = (result.get("cpu") or {}).get("target_percent", {}).get(n) \
                if key == "cpu_percent" else None
            rows.append({"figure": f"{label} {n} [{'%' if key == 'cpu_percent' else 'MB'}]",
                         "ours": cell(a), "baseline": cell(b), "ours/baseline": "-",
                         **{e: cell(((r.get("processes") or {}).get(n) or {}).get(key))
                            for e, r in extra.items()},
                         "target": "" if t is None else f"<= {t:g}"})
    return rows


def write_loop_results(result: dict, where: str | None = None,
                       commit_id: str | None = None) -> tuple[Path, Path]:
    """``result`` (``seatstack bench``'s real-time figures, ``--json``'s object) as
    ``<loop_results_name>.json`` and ``.md`` in ``where`` (default: benchmarks/results);
    returns the two paths."""
    from seat_common.results import write_results
    slim = {k: v for k, v in result.items() if k != "workdir"}
    for k in ("baseline", "live", "other_controller"):
        if isinstance(slim.get(k), dict):
            slim[k] = {kk: vv for kk, vv in slim[k].items() if kk != "workdir"}
    return write_results(
        loop_results_name(result["mode"]), slim, loop_rows(result), title=loop_title(result),
        out_dir=where, commit_id=commit_id,
        notes="Our graph, then the naive rclpy baseline graph for the same time, both read "
              "from the plant's own per-step record. Latency: state publish to the "
              "command's receive at the plant. Late step: the loop woke more than 1.5 ms "
              "after its previous wake. Missed step: no fresh command by the deadline. "
              "CPU: % of one core over the stepping window (the baseline: psutil from 8 s "
              "after its start).")


def _print_controller(ours: dict, other: dict, name: str) -> None:
    """Our graph with the LQR and with ``name``, measured the same way, one after the
    other in the same bench."""
    print(f"  the controller's cost: our graph with the LQR, then with {name}")
    _side_by_side(ours, other, "lqr", name)
    c = other.get("controller") or {}
    if "mpc_solves" in c:
        print(f"    MPC solves {c['mpc_solves']}, LQR fallbacks {c['mpc_fallbacks']}, "
              f"at the stroke limit {c['mpc_stroke_active']}; solve time p50 "
              f"{c['mpc_solve_p50_ms']} ms, p99 {c['mpc_solve_p99_ms']} ms (last 10 s), "
              f"max {c['mpc_solve_max_ms']} ms (whole drive)")


def _print_live(ours: dict, live: dict) -> None:
    """Our graph without and with a connected viewer, measured the same way."""
    print("  the live view's cost: our graph alone, and with the Foxglove bridge and a viewer "
          "subscribed to every channel")
    _side_by_side(ours, live, "no viewer", "viewer")
    got = live.get("viewer") or {}
    print("    viewer received: " + (", ".join(f"{t} {n}" for t, n in got.items()) or
                                     "nothing"))


def _side_by_side(ours: dict, live: dict, a_label: str, b_label: str) -> None:
    """Rates, latency, missed steps and CPU per process of two runs, in two columns."""
    print(f"    {'figure':<26}{a_label:>11}{b_label:>11}")
    for label, path in (("rate command [Hz]", "rate_hz.command"),
                        ("latency p99 [ms]", "latency_ms.p99"),
                        ("late steps (> 1.5 ms)", "late_steps"),
                        ("missed steps", "missed_steps"), ("lost commands", "lost_commands")):
        a, b = _get(ours, path), _get(live, path)
        fa = "n/a" if a is None else (f"{a:.3f}" if isinstance(a, float) else str(a))
        fb = "n/a" if b is None else (f"{b:.3f}" if isinstance(b, float) else str(b))
        print(f"    {label:<26}{fa:>11}{fb:>11}")
    pa = (ours.get("cpu") or {}).get("percent") or {}
    pb = (live.get("cpu") or {}).get("percent") or {}
    for n in list(pa) + [n for n in pb if n not in pa]:
        a, b = pa.get(n), pb.get(n)
        print(f"    {'CPU ' + n + ' [%]':<26}{'-' if a is None else f'{a:.1f}':>11}"
              f"{'-' if b is None else f'{b:.1f}':>11}")


def _print(r: dict) -> None:
    b = r.get("baseline") or {}
    m = r["mode"]
    print(f"seatstack bench: {m['duration_s']:g} s per graph"
          f"{', composed' if m['compose'] else ''}{', real-time settings' if m['rt'] else ''}"
          f"{', ' + str(m['load']) + ' CPU hogs' if m['load'] else ''}")
    rows = [("rate state [Hz]", "rate_hz.state"), ("rate command [Hz]", "rate_hz.command")]
    for k in ("period_ms", "latency_ms"):
        for q in ("p50", "p99", "p999", "max"):
            rows.append((f"{k.split('_')[0]} {q} [ms]", f"{k}.{q}"))
    rows += [("steps", "steps"), ("late steps (> 1.5 ms)", "late_steps"),
             ("missed steps", "missed_steps"), ("lost commands", "lost_commands")]
    print(f"  {'figure':<24}{'ours':>12}{'baseline':>12}{'ours/base':>11}{'target':>9}")
    for label, path in rows:
        a, c = _get(r, path), _get(b, path)
        ratio = f"{a / c:.2f}" if isinstance(a, (int, float)) and c else ""
        t = TARGETS.get(path)
        fa = "n/a" if a is None else (f"{a:.3f}" if isinstance(a, float) else str(a))
        fc = "" if c is None else (f"{c:.3f}" if isinstance(c, float) else str(c))
        print(f"  {label:<24}{fa:>12}{fc:>12}{ratio:>11}{'' if t is None else f'<= {t:g}':>9}")
    _print_cpu(r)
    if b:
        print("  processes (baseline): " + ", ".join(
            f"{n} {v['cpu_percent']:.0f}% {v['rss_mb']:.0f} MB" if v["cpu_percent"] is not None
            else f"{n} ? {v['rss_mb']:.0f} MB" for n, v in b["processes"].items()))


def _print_cpu(r: dict) -> None:
    """Our processes' CPU over the stepping window beside the targets (see bench.runner)."""
    cpu = r.get("cpu") or {}
    pct, work = cpu.get("percent") or {}, cpu.get("work_percent") or {}
    targets = cpu.get("target_percent") or {}
    window = cpu.get("window_s")
    print(f"  CPU (ours), % of one core over the {window or 0:.1f} s stepping window "
          "(work: until the node exited, its catch-up after the drive included):")
    print(f"    {'process':<18}{'CPU':>7}{'work':>7}{'RSS MB':>8}{'target':>9}")
    order = ["seat_sim", "lqr_controller", "road_profile", "comfort_monitor", "recorder",
             "composed", "launcher"]
    names = [n for n in order if n in r["processes"]] + [
        n for n in r["processes"] if n not in order]
    for n in names:
        v, t = pct.get(n), targets.get(n)
        w = work.get(n)
        verdict = "" if t is None or v is None else ("  ok" if v <= t else "  over")
        print(f"    {n:<18}{'?' if v is None else f'{v:.1f}':>7}"
              f"{'?' if w is None else f'{w:.1f}':>7}{r['processes'][n]['rss_mb']:>8.0f}"
              f"{'' if t is None else f'<= {t:g}':>9}{verdict}")

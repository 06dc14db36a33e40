"""``seatstack study``: reproduce the paper's study offline (figures, CSV, JSON, Markdown);
``--compare`` the controllers; ``--monte-carlo N`` draw N scenarios and give the
distribution of a_w per controller, on the job backend (``--jobs``, ``--scheduler``)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from seat_study.parallel import add_backend_args
from seatstack.commands._controllers import ControllerOption

__all__ = ["add_parser", "run"]


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.replace(" ", "").split(","):
        if "-" in part:
            a, b = part.split("-", 1)
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def add_parser(p) -> None:
    p.add_argument("--out", default="out/study", help="output directory [out/study]")
    p.add_argument("--classes", default="A,B,C,D", help="road classes, comma separated [A,B,C,D]")
    p.add_argument("--speeds", default=None,
                   help="speeds in km/h, comma separated [the paper's speeds per class]")
    p.add_argument("--distance", type=float, default=250.0, help="road length per run in m [250]")
    p.add_argument("--seeds", default=None,
                   help="road seeds: '0', '0,1,2' or '0-9'; several give mean and spread [0]")
    p.add_argument("--controller", default="lqr", metavar="NAME", action=ControllerOption,
                   help_text="the active controller, driven beside the passive seat, {names} "
                             "[lqr]", exclude=("passive",), describe=True)
    p.add_argument("--compare", default=None, metavar="CONTROLLERS", action=ControllerOption,
                   help_text="instead of the paper's study: compare these controllers, comma "
                             "separated, each {names} (e.g. passive,skyhook,pid,lqr,mpc,lqg), "
                             "on the 14 random-road scenarios and on humps, new and worn seat; "
                             "writes compare.md/.csv/.json and figures (docs/controllers.md)")
    mc = p.add_argument_group(
        "Monte Carlo", "--monte-carlo N draws N scenarios (road class, speed, driver mass, seat "
        "wear, road seed) and drives each under every controller; the ranges default to the "
        "paper's (docs/controllers.md, 'Monte Carlo')")
    mc.add_argument("--monte-carlo", type=int, default=None, metavar="N",
                    help="instead of the paper's study: N drawn scenarios; writes "
                         "montecarlo.md/.csv/.json and figures")
    mc.add_argument("--seed", type=int, default=None, metavar="S",
                    help="seed of the draw [0]; the same seed gives the same scenarios on "
                         "any backend")
    mc.add_argument("--controllers", default=None, metavar="LIST", action=ControllerOption,
                    help_text="controllers, comma separated, each {names} "
                              "[passive,skyhook,pid,lqr]")
    mc.add_argument("--duration", type=float, default=None, metavar="S",
                    help="drive each scenario this long in s instead of --distance")
    mc.add_argument("--mc-mass", default=None, metavar="LO:HI",
                    help="driver mass range in kg, on a 20 kg seat [50:120]")
    mc.add_argument("--mc-wear", default=None, metavar="LO:HI",
                    help="seat wear: k1 and c1 each at a factor of Table 1's in this range "
                         "[0.5:1]")
    mc.add_argument("--mc-speed", default=None, metavar="LO:HI",
                    help="speed range in km/h for every class [the paper's per class: "
                         "A 40:120, B 40:100, C 40:80, D 40:60]")
    add_backend_args(mc)
    p.add_argument("--no-figures", action="store_true", help="tables only")
    p.add_argument("--no-sweeps", action="store_true", help="skip seat-wear and driver-mass sweeps")
    p.add_argument("--estimation", action="store_true",
                   help="also compare full-state LQR with LQR on a Kalman estimate from "
                        "measurable signals and an LQG design (docs/estimation.md; ~15 s/seed)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _progress_bar(label: str):
    """A rich progress bar as a context manager yielding ``prog(done, total, text)``."""
    import contextlib

    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn)

    @contextlib.contextmanager
    def bar():
        with Progress(TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("{task.description}"), TimeElapsedColumn(),
                      transient=True) as b:
            task = b.add_task("", total=None)
            yield lambda done, total, text: b.update(task, completed=done, total=total,
                                                     description=text)
    return bar()


def _compare(args, seeds) -> int:
    from seat_study.compare import parse_controllers, run_compare, write_compare
    ctrls = parse_controllers(args.compare)
    out = Path(args.out)
    t0 = time.perf_counter()
    if args.quiet:
        rows = run_compare(ctrls, seeds, args.distance)
    else:
        with _progress_bar("compare") as prog:
            rows = run_compare(ctrls, seeds, args.distance, progress=prog)
    t_sim = time.perf_counter() - t0
    files = write_compare(rows, out, figures=not args.no_figures)
    text = (out / "compare.md").read_text()
    print("\n".join(line for line in text.splitlines() if line.startswith("| mean")
                    or line.startswith("# ")))
    print(f"{len(rows)} simulations in {t_sim:.1f} s; {len(files)} files in {out}/ "
          f"(tables: {out / 'compare.md'})")
    return 0


#: (option, attribute) that only --monte-carlo reads
_MC_ONLY = (("--seed", "seed"), ("--controllers", "controllers"), ("--duration", "duration"),
            ("--mc-mass", "mc_mass"), ("--mc-wear", "mc_wear"), ("--mc-speed", "mc_speed"),
            ("--jobs", "jobs"), ("--scheduler", "scheduler"))


def _monte_carlo(args) -> int:
    from seatstack.errors import SeatstackError
    from seat_study.parallel import backend_from_args
    from seat_study.montecarlo import McRanges, parse_range
    from seat_study.montecarlo_job import DEFAULT_MC_CONTROLLERS, parse_mc_controllers
    from seat_study.montecarlo_report import console_summary, write_monte_carlo
    from seat_study.montecarlo_run import check_length, run_monte_carlo
    if args.seeds is not None:
        raise SeatstackError("--seeds does not go with --monte-carlo (the road seeds are "
                             "drawn; --seed S seeds the draw)")
    if args.compare is not None:
        raise SeatstackError("--compare does not go with --monte-carlo (name the "
                             "controllers with --controllers)")
    if args.estimation:
        raise SeatstackError("--estimation does not go with --monte-carlo (add lqg to "
                             "--controllers)")
    if args.speeds is not None:
        raise SeatstackError("--speeds does not go with --monte-carlo (speeds are drawn: "
                             "--mc-speed LO:HI)")
    n = args.monte_carlo
    if n < 1:
        raise SeatstackError(f"--monte-carlo: give at least 1 scenario, got {n}")
    ctrls = (parse_mc_controllers(args.controllers) if args.controllers is not None
             else DEFAULT_MC_CONTROLLERS)
    seed = 0 if args.seed is None else args.seed
    if seed < 0:
        raise SeatstackError(f"--seed must be an integer >= 0, got {seed}")
    drawn = {}
    for option, attr, field in (("--mc-mass", "mc_mass", "driver_mass_kg"),
                                ("--mc-wear", "mc_wear", "wear"),
                                ("--mc-speed", "mc_speed", "speed_kmh")):
        if getattr(args, attr) is not None:
            drawn[field] = parse_range(option, getattr(args, attr))
    ranges = McRanges(classes=tuple(c.strip() for c in args.classes.split(",") if c.strip()),
                      **drawn)
    check_length(args.distance, args.duration, ranges)
    backend = backend_from_args(args.jobs, args.scheduler, n)
    out = Path(args.out)
    print(f"seatstack study --monte-carlo: {n} scenarios (seed {seed}) x "
          f"{', '.join(ctrls)} on {backend.describe()}", file=sys.stderr)
    t0 = time.perf_counter()
    kw = dict(ranges=ranges, controllers=ctrls, distance_m=args.distance,
              duration_s=args.duration, backend=backend)
    if args.quiet or not sys.stdout.isatty():
        res = run_monte_carlo(n, seed, **kw)
    else:
        with _progress_bar("monte carlo") as prog:
            res = run_monte_carlo(n, seed, progress=lambda d, t: prog(
                d, t, f"scenario {d}/{t}"), **kw)
    t_sim = time.perf_counter() - t0
    files = write_monte_carlo(res, out, figures=not args.no_figures)
    print(console_summary(res))
    for name, error in res.failures:
        print(f"warning: scenario {name} failed: {error}", file=sys.stderr)
    ran = len(res.rows)
    print(f"{ran} scenarios x {len(ctrls)} controllers in {t_sim:.1f} s on "
          f"{backend.describe()} ({ran / t_sim:.2f} scenarios/s); {len(files)} files in "
          f"{out}/ (report: {out / 'montecarlo.md'})")
    return 1 if res.failures else 0


def run(args) -> int:
    from seatstack.errors import SeatstackError
    from seat_study.runner import StudyConfig, run_study
    if args.monte_carlo is not None:
        return _monte_carlo(args)
    for option, attr in _MC_ONLY:
        if getattr(args, attr) is not None:
            raise SeatstackError(f"{option} needs --monte-carlo N")
    if args.seeds is None:
        args.seeds = "0"
    try:
        seeds = tuple(_seeds(args.seeds))
        speeds = (tuple(float(s) for s in args.speeds.split(",") if s.strip())
                  if args.speeds else None)
    except ValueError:
        raise SeatstackError(f"--seeds/--speeds: cannot parse {args.seeds!r} / {args.speeds!r}"
                             ) from None
    if not seeds:
        raise SeatstackError("--seeds: give at least one seed")
    if args.compare is not None:
        return _compare(args, seeds)
    cfg = StudyConfig(classes=tuple(c.strip() for c in args.classes.split(",") if c.strip()),
                      speeds=speeds, seeds=seeds, distance_m=args.distance,
                      controller=args.controller, sweeps=not args.no_sweeps)
    cfg.scenarios()  # validates classes and speeds before any work
    out = Path(args.out)
    t0 = time.perf_counter()
    if args.quiet:
        res = run_study(cfg)
    else:
        with _progress_bar("study") as prog:
            res = run_study(cfg, prog)
    t_sim = time.perf_counter() - t0
    from seat_study.report import write_tables
    files = write_tables(res, out)
    if not args.no_figures:
        from seat_study.figures import write_figures
        files += write_figures(res, out)
    if args.estimation:
        from seat_study.estimation import run_estimation_comparison, write_estimation_outputs
        rows = run_estimation_comparison(seeds=cfg.seeds, distance_m=cfg.distance_m)
        files += write_estimation_outputs(rows, out / "estimation")
    print((out / "summary.md").read_text().split("\n## ")[0])
    print(f"{len(res.runs) + len(res.wear) + len(res.mass)} simulations in {t_sim:.1f} s; "
          f"total {time.perf_counter() - t0:.1f} s; {len(files)} files in {out}/")
    return 0

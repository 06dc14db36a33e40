"""``seatstack analyze BAG [BAG ...] --out DIR``: replay analysis of recorded bags.

Each BAG is a ``seatstack run`` directory (its ``graph/`` bag is read) or any rosbag2 MCAP
directory. Writes ``DIR/report.md``, ``DIR/report.html`` (figures embedded), ``DIR/summary.json``
(every number of the report) and the PNG figures, one folder per bag. See docs/analysis.md.

**A fleet.** A directory that is not a run itself (searched recursively), a quoted glob, or
``--group-by`` selects the fleet analysis (:mod:`seat_analysis.fleet`): a per-run table
and, per group, the daily exposure A(8) and daily VDV against Directive 2002/44/EC; cached,
in parallel (``--jobs``, ``--scheduler``). Exit code 0; 3 when some runs failed (each named
on one line, skipped, the rest analysed); 2 for bad input or when no run could be analysed.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from seatstack.errors import BagError
from seat_study.parallel import add_backend_args

__all__ = ["add_parser", "run", "check_out_dir"]


def add_parser(p) -> None:
    p.add_argument("bags", nargs="+", metavar="BAG",
                   help="run directory or rosbag2 MCAP directory (several: a comparison)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory for the report, summary.json and figures")
    p.add_argument("--topic", action="append", default=[], metavar="ROLE=NAME",
                   help="read a role from another topic, e.g. imu=/bench1/seat/imu "
                        "(roles: imu, state, command, tyre, diagnostics, aw_rms, mtvv, vdv, "
                        "crest_factor, running_rms); repeatable")
    p.add_argument("--label", action="append", default=[], metavar="TEXT",
                   help="label of each bag, in order (default: road, speed and controller)")
    p.add_argument("--gravity", type=float, default=None, metavar="M_S2",
                   help="gravity subtracted from linear_acceleration.z [9.80665]; 0 for a "
                        "gravity-compensated accelerometer")
    p.add_argument("--fs", type=float, default=None, metavar="HZ",
                   help="accelerometer sample rate [from the stamps]")
    p.add_argument("--exposure-hours", type=float, default=8.0, metavar="H",
                   help="daily exposure for A(8) and the daily VDV [8]")
    p.add_argument("--plant-diag", default="seat_sim", metavar="TEXT",
                   help="name (part) of the plant's /diagnostics status [seat_sim]")
    p.add_argument("--no-html", action="store_true", help="skip report.html")
    p.add_argument("--no-figures", action="store_true",
                   help="numbers only: no PNG figures (faster for many bags)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    g = p.add_argument_group("a fleet (a directory of runs, a quoted glob, or --group-by)")
    g.add_argument("--group-by", default=None, metavar="KEY[,KEY...]",
                   help="group the runs for the daily exposure: day, dir, namespace, "
                        "controller, road, speed, seed, run, or a tag (seat, driver, ...: "
                        "the bag's metadata.yaml custom_data, or a KEY=VALUE directory) "
                        "[day]")
    g.add_argument("--tz", default=None, metavar="ZONE",
                   help="time zone of the day key, e.g. Europe/Berlin [UTC]")
    g.add_argument("--cache", default=None, metavar="DIR",
                   help="directory of the run cache fleet_cache.json [--out]")
    g.add_argument("--no-cache", action="store_true",
                   help="read every run again (and write no cache)")
    g.add_argument("--fleet", action="store_true",
                   help="fleet analysis of the BAGs given, even when each is a run")
    add_backend_args(g)


def check_out_dir(out: Path) -> Path:
    """Create ``out`` if needed and check that it can be written (one-line errors)."""
    if out.exists() and not out.is_dir():
        raise BagError(f"--out {str(out)!r} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".seatstack_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise BagError(f"--out {str(out)!r} is not writable ({exc.strerror or exc}); choose "
                       "another directory") from None
    return out


class _Progress:
    """A rich progress bar per bag (bytes read), on stderr when it is a terminal."""

    def __init__(self, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import (BarColumn, DownloadColumn, Progress, TextColumn,
                                       TimeRemainingColumn, TransferSpeedColumn)
            self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                DownloadColumn(), TransferSpeedColumn(), TimeRemainingColumn(),
                                console=Console(stderr=True), transient=True)

    def __enter__(self):
        if self.bar is not None:
            self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.stop()

    def task(self, path: str):
        if self.bar is None:
            return None
        name = Path(path).name or path
        task = self.bar.add_task(f"reading {name}", total=None)

        def update(done: int, total: int) -> None:
            self.bar.update(task, completed=done, total=total)
        return update


def _is_fleet(args) -> bool:
    from seat_analysis.fleet_discover import selects_fleet
    return bool(args.fleet or args.group_by is not None or selects_fleet(args.bags))


def run(args) -> int:
    if _is_fleet(args):
        return run_fleet(args)
    if args.jobs is not None or args.scheduler is not None:
        print("note: --jobs and --scheduler apply to a fleet analysis only; these bags are "
              "read in this process", file=sys.stderr)
    from seat_sim.params import GRAVITY_M_S2

    from seat_analysis.extract import find_bag_dir
    from seat_analysis.pipeline import analyze, parse_remap
    from seat_analysis.report import write_report
    remap = parse_remap(args.topic)
    for bag in args.bags:           # a missing bag is refused before --out is created
        find_bag_dir(bag)
    out = check_out_dir(Path(args.out))
    gravity = GRAVITY_M_S2 if args.gravity is None else args.gravity
    show = not args.quiet and sys.stderr.isatty() and os.environ.get("TERM") != "dumb"
    with _Progress(show) as prog:
        doc = analyze(args.bags, out, remap=remap, labels=args.label, gravity_m_s2=gravity,
                      fs_hz=args.fs, exposure_h=args.exposure_hours,
                      plant_diag=args.plant_diag, figures=not args.no_figures,
                      progress_for=prog.task)
    files = write_report(doc, out, html_report=not args.no_html)
    files += _bus_logs(args.bags, out)
    for e in doc["bags"]:
        c = e["comfort"]
        live = "–" if c["aw_rms_monitor"] is None else f"{c['aw_rms_monitor']:.4f}"
        diff = c["rel_diff"].get("aw_rms")
        diff_s = "" if diff is None else f" ({100 * diff + 0.0:+.3f} %)"
        lat = (e["timing"].get("latency_ms") or {}).get("p99")
        lat_s = "" if lat is None else f", latency p99 {lat:.2f} ms"
        print(f"{e['label']}: a_w RMS {c['aw_rms']:.4f} m/s^2 recomputed, {live} live"
              f"{diff_s}; {', '.join(c['comfort'])}; {c['n_samples']} samples, "
              f"{e['timing']['gaps']['missing']} missing{lat_s}")
        if c["agrees"] is False:
            print(f"  WARNING: recomputed and live metrics differ by more than "
                  f"{100 * c['agrees_within']:g} %: {c['rel_diff']}", file=sys.stderr)
    for f in files:
        print(f"wrote {f}")
    return 0


def _bus_logs(bags: list[str], out: Path) -> list[Path]:
    """``--plant canopen`` runs: their bus logs (RUN/bus.asc) read back into
    ``out/bus.json``, one line each printed (seat_canopen.buslog)."""
    found = [(b, Path(b) / "bus.asc") for b in bags if (Path(b) / "bus.asc").is_file()]
    if not found:
        return []
    import json

    from seat_analysis.extract import load_run
    from seat_canopen.buslog import analyze_bus_log
    rows = []
    for bag, log in found:
        try:
            why = load_run(bag).applied_why
        except BagError:
            why = None
        r = analyze_bus_log(log, applied_why=why)
        r["bag"] = str(bag)
        rows.append(r)
        sy, lat = r["sync"], r["sync_to_rpdo"]
        fresh = ("" if "applied_fresh" not in lat else
                 f"; SYNC periods with an RPDO {lat['periods_with_rpdo']}, fresh steps in "
                 f"/seat/applied {lat['applied_fresh']} of {lat['applied_steps']}")
        print(f"{bag}: bus log {r['frames']} frames, load max {100 * r['load_max']['nominal']:.1f}"
              f" % ({100 * r['load_max']['worst']:.1f} % with worst-case stuffing) at "
              f"{r['bitrate'] / 1e6:g} Mbit/s; SYNC period {sy['period_ms_mean']:.3f} ms, "
              f"jitter p99 {sy['jitter_ms_p99']:.3f} ms; SYNC-to-RPDO p50 "
              f"{lat['p50_ms'] or 0:.3f} ms, p99 {lat['p99_ms'] or 0:.3f} ms{fresh}")
    path = out / "bus.json"
    path.write_text(json.dumps(rows, indent=1))
    return [path]


class _JobProgress:
    """A rich progress bar over the runs (on stderr, when it is a terminal)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled, self.bar, self.task = enabled, None, None

    def start(self, n_cached: int, n_read: int, backend) -> None:
        if not self.enabled or not n_read:
            return
        from rich.console import Console
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                   TimeElapsedColumn, TimeRemainingColumn)
        self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                            MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                            console=Console(stderr=True), transient=True)
        self.bar.start()
        self.task = self.bar.add_task(f"runs ({backend.describe()}, {n_cached} cached)",
                                      total=n_read)

    def __call__(self, done: int, total: int) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=done, total=total)

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def _reached(flag) -> str:
    return "-" if flag is None else ("REACHED" if flag else "no")


def run_fleet(args) -> int:
    """The fleet analysis (see the module doc); its exit code."""
    from seat_sim.params import GRAVITY_M_S2

    from seat_analysis.fleet import analyze_fleet
    from seat_analysis.fleet_cache import CACHE_FILE
    from seat_analysis.fleet_groups import parse_group_by
    from seat_analysis.fleet_report import hours, write_fleet
    from seat_analysis.fleet_run import FleetOptions
    from seat_analysis.pipeline import parse_remap
    if args.label:
        raise BagError("--label names the bags of a per-bag report; a fleet's runs are "
                       "named by their paths")
    keys = parse_group_by(args.group_by)
    remap = parse_remap(args.topic)
    from seat_analysis.extract import _roles
    _roles(remap)                                    # an unknown role: refused now
    opts = FleetOptions(gravity_m_s2=GRAVITY_M_S2 if args.gravity is None else args.gravity,
                        fs_hz=args.fs, remap=tuple(sorted(remap.items())))
    from seat_analysis.fleet_discover import discover
    discover(args.bags)                              # nothing found: refused before --out
    out = check_out_dir(Path(args.out))
    cache = None
    if not args.no_cache:
        cache_dir = check_out_dir(Path(args.cache)) if args.cache else out
        cache = cache_dir / CACHE_FILE
    show = not args.quiet and sys.stderr.isatty() and os.environ.get("TERM") != "dumb"
    prog = _JobProgress(show)
    try:
        doc = analyze_fleet(args.bags, options=opts, group_by=keys, tz=args.tz,
                            jobs=args.jobs, scheduler=args.scheduler, cache_path=cache,
                            progress=prog, on_start=prog.start)
    finally:
        prog.stop()
    files = write_fleet(doc, out, figures=not args.no_figures)
    c = doc["counts"]
    print(f"fleet: {c['found']} runs, {c['analysed']} analysed ({c['cached']} from the "
          f"cache, {c['read']} read), {c['failed']} failed; {doc['drive_s'] / 3600:.3g} h of "
          f"drive; grouped by {','.join(keys)}; backend {doc['backend']}")
    if doc.get("cache_note"):
        print(f"note: {doc['cache_note']}", file=sys.stderr)
    for f in doc["failed"]:
        print(f"FAILED {f['run']}: {f['error']} (skipped)", file=sys.stderr)
    for g in doc["groups"]:
        name = ", ".join(f"{k}={v}" for k, v in g["key"].items())
        vdv = "-" if g["vdv_m_s175"] is None else f"{g['vdv_m_s175']:.3g}"
        print(f"  {name}: {g['runs']} runs, {hours(g['exposure_s'])}; "
              f"A(8) {g['a8_m_s2']:.3g} m/s^2 (action 0.5 {_reached(g['a8_action_reached'])}"
              f", limit 1.15 {_reached(g['a8_limit_reached'])}; action after "
              f"{hours(g['time_to_a8_action_s'])}); VDV {vdv} m/s^1.75 (action 9.1 "
              f"{_reached(g['vdv_action_reached'])}, limit 21 "
              f"{_reached(g['vdv_limit_reached'])}; action after "
              f"{hours(g['time_to_vdv_action_s'])})")
    for f in files:
        print(f"wrote {f}")
    if not doc["runs"]:
        print(f"ERROR: none of the {c['found']} runs could be analysed (see the FAILED lines)",
              file=sys.stderr)
        return 2
    return 3 if doc["failed"] else 0

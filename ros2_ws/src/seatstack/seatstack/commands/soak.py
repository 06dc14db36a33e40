"""``seatstack soak``: the graph for a long drive with a controller SIGKILL + restart every
``--fault-period`` s; reports memory growth per process, message loss in the recorder, every
watchdog trip with its reaction time, and the final bag's integrity (docs/safety.md)."""
from __future__ import annotations

import json

__all__ = ["add_parser", "run"]


def add_parser(p) -> None:
    p.add_argument("--duration", type=float, default=600.0, help="drive time in s [600]")
    p.add_argument("--fault-period", type=float, default=60.0,
                   help="SIGKILL and restart the controller every N s [60]")
    p.add_argument("--restart-delay", type=float, default=1.0,
                   help="seconds between the kill and the new controller [1]")
    p.add_argument("--warmup", type=float, default=None,
                   help="memory growth is measured after this much of each process's life "
                        "[30 s, or duration/5 if shorter]")
    p.add_argument("--road", default="B", help="road class [B]")
    p.add_argument("--speed", type=float, default=100.0, help="bus speed in km/h [100]")
    p.add_argument("--seed", type=int, default=0, help="road seed [0]")
    p.add_argument("--params", default=None, help="ROS 2 params YAML applied to the nodes")
    p.add_argument("--bag", default=None,
                   help="run directory (must not exist or be empty) [bags/<time>_soak]")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID for the graph")
    p.add_argument("--no-rt", dest="rt", action="store_false", default=True,
                   help="normal scheduling (default: the real-time profile where permitted)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no status display")


def run(args) -> int:
    from seatstack.soak.runner import SoakOptions, format_report, run_soak
    warmup = args.warmup
    if warmup is None:
        warmup = min(30.0, args.duration / 5) if args.duration == args.duration else 0.0
    opt = SoakOptions(duration_s=args.duration, fault_period_s=args.fault_period,
                      restart_delay_s=args.restart_delay, warmup_s=warmup, road=args.road,
                      speed_kmh=args.speed, seed=args.seed, bag=args.bag,
                      domain_id=args.domain_id, params=args.params, rt=args.rt)
    opt.validate()
    # the live status display (rich on a terminal, plain lines otherwise) on stderr
    report = run_soak(opt, status=not args.quiet and not args.json)
    if args.json:
        print(json.dumps(report, indent=1, default=str))
    else:
        print(format_report(report))
    return 0 if report["ok"] else 1

"""``seatstack bag``: inspect, recover or play an MCAP bag directory.

Each action is one entry in :data:`ACTIONS`: ``(name, help, add_arguments, run)``. Adding
``play`` means writing its two functions and one line in that tuple.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable

__all__ = ["add_parser", "run", "ACTIONS"]


def _add_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag_dir", metavar="DIR",
                        help="bag directory (holds metadata.yaml and <name>_N.mcap)")


def _run_info(args: argparse.Namespace) -> int:
    from seat_common.bag import bag_info, format_info

    print(format_info(bag_info(args.bag_dir)))
    return 0


def _run_recover(args: argparse.Namespace) -> int:
    from seat_common.bag import recover

    print(recover(args.bag_dir).format())
    return 0


def _add_play(parser: argparse.ArgumentParser) -> None:
    _add_dir(parser)
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor [1]")
    parser.add_argument("--topics", nargs="+", default=None, help="topics to play [all]")
    parser.add_argument("--remap", nargs="+", default=[], metavar="OLD=NEW",
                        help="rename topics on playback")
    parser.add_argument("--clock", action="store_true", help="also publish /clock")
    parser.add_argument("--wait-for-subscribers", type=float, default=2.0, metavar="S",
                        help="wait up to S seconds for subscribers before playing [2]")


def _run_play(args: argparse.Namespace) -> int:
    from seatstack.errors import BagError
    from seatstack.replay import play

    remap = {}
    for item in args.remap:
        if "=" not in item:
            raise BagError(f"--remap expects OLD=NEW, got {item!r}")
        old, new = item.split("=", 1)
        remap[old] = new
    counts = play(args.bag_dir, rate=args.rate, topics=args.topics, remap=remap,
                  clock=args.clock, wait_for_subscribers_s=args.wait_for_subscribers)
    for topic, n in counts.items():
        print(f"{topic}: {n} messages")
    return 0


#: (action, one-line help, adds the action's arguments, runs it and returns the exit code)
ACTIONS: tuple[tuple[str, str, Callable[[argparse.ArgumentParser], None],
                     Callable[[argparse.Namespace], int]], ...] = (
    ("info", "what ros2 bag info shows: files, size, duration, topics, counts, rates",
     _add_dir, _run_info),
    ("recover", "rebuild a bag whose recorder was killed (keeps the damaged originals)",
     _add_dir, _run_recover),
    ("play", "republish a bag onto live ROS topics with its recorded timing",
     _add_play, _run_play),
)


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register ``seatstack bag <action>`` subcommands on ``parser``."""
    sub = parser.add_subparsers(dest="bag_action", metavar="ACTION")
    sub.required = True
    for name, help_text, add_arguments, action in ACTIONS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_arguments(p)
        p.set_defaults(_bag_run=action)


def run(args: argparse.Namespace) -> int:
    """Run the chosen action; its errors (``BagError``) are printed by the CLI as ERROR."""
    return int(args._bag_run(args) or 0)

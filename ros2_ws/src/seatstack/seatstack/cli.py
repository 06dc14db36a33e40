"""``seatstack``: the command-line entry point.

Each subcommand lives in ``seatstack/commands/<name>.py`` and provides
``add_parser(subparsers)`` (which registers its options) and ``run(args) -> int``.
Errors that are the user's (bad input) print one ``ERROR: ...`` line and exit 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import USER_ERRORS

__all__ = ["main", "COMMANDS"]

#: (subcommand, module under seatstack.commands, one-line help)
COMMANDS = (
    ("run", "run", "run the ROS 2 node graph for one drive (default: B road, 100 km/h, LQR)"),
    ("study", "study", "reproduce the paper's study offline (figures, CSV, results.json)"),
    ("gains", "gains", "print the LQR gain, the closed-loop poles and the paper's K"),
    ("comfort", "comfort", "ISO 2631-1 metrics of a CSV accelerometer log"),
    ("bag", "bag", "inspect, recover or replay an MCAP bag"),
    ("analyze", "analyze", "replay analysis of one or more bags into a report"),
    ("bench", "bench", "benchmark the 1 kHz loop against a naive rclpy baseline"),
    ("soak", "soak", "long run with periodic injected faults"),
    ("param", "param", "get, set or list a parameter of a running node"),
    ("lifecycle", "lifecycle", "get the state of a managed node, or trigger a transition"),
    ("top", "top", "attach to a running graph: rates, held steps, a_w, each node's level"),
    ("keygen", "keygen", "write a new 256-bit device key (mode 0600) for the actuator link"),
)


class _Parser(argparse.ArgumentParser):
    """argparse with the stack's error style: one ``ERROR:`` line naming the command, exit 2
    (``--help`` still prints the full usage)."""

    def error(self, message: str):
        print(f"ERROR: {self.prog}: {message} (see `{self.prog} --help`)", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="seatstack",
        description="Real-time ROS 2 control stack for an active bus-driver seat suspension.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, module, help_text in COMMANDS:
        try:
            mod = importlib.import_module(f"seatstack.commands.{module}")
        except ModuleNotFoundError as exc:
            if exc.name == f"seatstack.commands.{module}":
                continue  # not built yet
            raise
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_parser(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except USER_ERRORS as exc:
        print(f"ERROR: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `seatstack gains --json | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())

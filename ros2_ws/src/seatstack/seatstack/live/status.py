"""The graph's live status from its ``/diagnostics`` (no rclpy): the model and its views.

Every node of the stack publishes one DiagnosticStatus a second with its counters
(docs/interfaces.md). :class:`GraphStatus` keeps the last two of each node and derives, by
differences of counters over the publishers' own stamps (not the receive times):

* the drive time [s] and distance [m], out of the total when it is known;
* the state rate (the plant's ``published`` counter) and the command rate (the controller's
  ``commands``) [Hz];
* the held fraction (plant ``missed_steps`` / ``steps``: steps without a fresh command) and
  the samples the plant skipped on overruns;
* the running a_w [m/s²] and its ISO 2631-1 Table 4 label (the comfort monitor's);
* the plant's state: active, inactive, waiting, fail-passive, ...;
* the last WARN or ERROR of any node.

A rate is one that is happening: a node not heard from for longer than it takes to publish
(:meth:`NodeStatus.silent`) shows 0, not its last figure. In lockstep (the plant says so in
its statuses) the other nodes run on the simulated clock and stamp their statuses with it,
and they publish nothing while the plant stands still; so the rates are per second of the
wall clock: the state and command rates are the plant's own counts (``published``,
``cmd_received``) over its stamps, which are wall-clock ones, the other nodes' rates are over
the receive times, and the line gives the real-time factor (simulated over wall seconds)
and, when the plant is stalled, what it waits for (``lockstep_waiting_for``).

:func:`render` draws it for ``rich`` (``seatstack run``'s status display, ``seatstack
top``); :func:`plain_line` is the one-line form for a log or CI, where stderr is no
terminal. Listening costs one /diagnostics subscription: ~5 messages a second.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

__all__ = ["NodeStatus", "GraphStatus", "status_from_msg", "render", "plain_line",
           "LEVELS", "SILENT_S"]

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}

#: A node not heard from for longer than this [s] (or 2.5 of its last intervals between
#: statuses, whichever is longer) is silent: its rates show 0. Nodes publish once a second.
SILENT_S = 3.0
#: a status sooner than this [s] after the last (a node's extra report, such as at the end of
#: a drive) replaces it rather than starting a new rate interval: a rate over a few
#: milliseconds of counts is noise (once: "command 673568.0 Hz")
MIN_RATE_WINDOW_S = 0.5

_PLANTS = ("seat_sim", "seat_driver", "seat_canopen")


def status_from_msg(st) -> dict:
    """A ``diagnostic_msgs/DiagnosticStatus`` as a plain dict (level as int)."""
    level = st.level
    return {"name": st.name, "level": level[0] if isinstance(level, (bytes, bytearray))
            else int(level), "message": st.message, "hardware_id": st.hardware_id,
            "values": {kv.key: kv.value for kv in st.values}}


def _num(values: dict, key: str) -> float | None:
    try:
        return float(values[key])
    except (KeyError, TypeError, ValueError):
        return None


@dataclass
class NodeStatus:
    """The last two statuses of one node (``hardware_id``), with their stamps [s]."""

    node: str
    level: int = 0
    message: str = ""
    values: dict = field(default_factory=dict)
    stamp_s: float = 0.0
    received_s: float = 0.0           # time.monotonic() of the last one
    prev_values: dict | None = None
    prev_stamp_s: float = 0.0
    prev_received_s: float = 0.0

    def rate(self, key: str, now_s: float | None = None,
             received: bool = False) -> float | None:
        """d(counter)/dt over the last two statuses [1/s], None until there are two: over
        the node's stamps, or (``received``) over the receive times [time.monotonic() s].
        With ``now_s`` (time.monotonic() [s]), 0 if the node is :meth:`silent` by then."""
        if self.prev_values is None:
            return None
        t0, t1 = ((self.prev_received_s, self.received_s) if received
                  else (self.prev_stamp_s, self.stamp_s))
        if t1 <= t0:
            return None
        a, b = _num(self.prev_values, key), _num(self.values, key)
        if a is None or b is None or b < a:     # b < a: the node restarted, counting from 0
            return None
        if now_s is not None and self.silent(now_s):
            return 0.0
        return (b - a) / (t1 - t0)

    def silent(self, now_s: float) -> bool:
        """No status for longer than SILENT_S, or 2.5 of the last interval between two (a
        node on the simulated clock publishes more rarely when the drive runs slower than
        real time), at ``now_s`` [time.monotonic() s]."""
        gap = self.received_s - self.prev_received_s if self.prev_values is not None else 0.0
        return now_s - self.received_s > max(SILENT_S, 2.5 * gap)

    @property
    def short_name(self) -> str:
        return self.node.rsplit("/", 1)[-1]


class GraphStatus:
    """What the graph's /diagnostics say (see the module docstring).

    ``total_s``: the drive's length [s] if known; ``speed_kmh``: for the distance.
    """

    def __init__(self, total_s: float | None = None, speed_kmh: float | None = None,
                 namespace: str = "") -> None:
        self.total_s = total_s
        self.speed_kmh = speed_kmh
        self.namespace = namespace.rstrip("/")
        self.nodes: dict[str, NodeStatus] = {}
        self.last_problem: dict | None = None      # {node, level, message, stamp_s}
        self.received = 0

    def update(self, st: dict, stamp_s: float, now_s: float | None = None) -> None:
        """One status (:func:`status_from_msg`) published at ``stamp_s`` [s]."""
        node = st.get("hardware_id") or st["name"]
        if self.namespace and not node.startswith(self.namespace + "/"):
            return                                  # another graph's node on this domain
        ns = self.nodes.get(node)
        if ns is None:
            ns = self.nodes[node] = NodeStatus(node)
        received_s = time.monotonic() if now_s is None else now_s
        if st["values"] and ns.values and stamp_s >= ns.stamp_s + MIN_RATE_WINDOW_S:
            ns.prev_values, ns.prev_stamp_s = ns.values, ns.stamp_s
            ns.prev_received_s = ns.received_s
        ns.level, ns.message, ns.stamp_s = st["level"], st["message"], stamp_s
        if st["values"]:
            # merged: a fault report carries only some of the keys (the counters, not the
            # drive time); the others keep their last value
            ns.values = {**ns.values, **st["values"]}
        ns.received_s = received_s
        self.received += 1
        if st["level"] >= 1:
            self.last_problem = {"node": ns.short_name, "level": LEVELS.get(st["level"], "?"),
                                 "message": st["message"], "stamp_s": stamp_s,
                                 "received_s": ns.received_s}

    def _find(self, *names: str) -> NodeStatus | None:
        for ns in self.nodes.values():
            if ns.short_name in names:
                return ns
        return None

    def plant_state(self, plant: NodeStatus | None) -> str:
        if plant is None:
            return "not seen"
        msg, life = plant.message, plant.values.get("lifecycle", "")
        if "fail-passive" in msg or "watchdog" in msg:
            return "fail-passive"
        if life and life != "active":
            return life
        waiting = plant.values.get("lockstep_waiting_for")
        if waiting:
            secs = _num(plant.values, "lockstep_waiting_s")
            return (f"stalled{'' if secs is None else f' {secs:.0f} s'}, waiting for "
                    f"{waiting}")
        if msg.startswith("waiting"):
            return "waiting"
        if "u = 0" in msg or "passive" in msg:
            return "passive"
        return "active" if plant.level == 0 else "active (" + LEVELS[plant.level] + ")"

    def snapshot(self) -> dict:
        """Every figure as plain values (``seatstack top --json``)."""
        plant = self._find(*_PLANTS)
        ctl = self._find("lqr_controller")
        mon = self._find("comfort_monitor")
        pv = plant.values if plant else {}
        drive_s = _num(pv, "sim_time_s")
        total_s = self.total_s or _num(pv, "drive_duration_s") or None
        steps = _num(pv, "steps")
        missed = _num(pv, "missed_steps")
        if missed is None and _num(pv, "hw_cmd_held") is not None:   # the driver's device
            missed = _num(pv, "hw_cmd_held")
            steps = missed + (_num(pv, "hw_cmd_fresh") or 0.0)
        skipped = _num(pv, "samples_skipped")
        mv = mon.values if mon else {}
        now = time.monotonic()
        # lockstep: every node but the plant is on the simulated clock (module docstring)
        lockstep = plant is not None and str(pv.get("lockstep", "")).lower() in ("true", "1")
        if lockstep:
            command_rate = plant.rate("cmd_received", now)
        else:
            command_rate = ctl.rate("commands", now) if ctl else None
        problem = None
        if self.last_problem:
            problem = {k: v for k, v in self.last_problem.items() if k != "received_s"}
            problem["age_s"] = round(now - self.last_problem["received_s"], 1)
        out = {
            "drive_s": drive_s, "total_s": total_s,
            "distance_m": (drive_s * self.speed_kmh / 3.6
                           if drive_s is not None and self.speed_kmh else None),
            "total_m": (total_s * self.speed_kmh / 3.6
                        if total_s and self.speed_kmh else None),
            "state_rate_hz": plant.rate("published", now) if plant else None,
            "command_rate_hz": command_rate,
            "lockstep": lockstep,
            "real_time_factor": plant.rate("sim_time_s", now) if lockstep else None,
            "waiting_for": (pv.get("lockstep_waiting_for") or None) if lockstep else None,
            "steps": steps,
            "held_fraction": missed / steps if missed is not None and steps else None,
            "missed_steps": missed,
            "samples_skipped": skipped,
            "aw_rms": _num(mv, "aw_rms"), "comfort": mv.get("comfort"),
            "plant": plant.short_name if plant else None,
            "plant_state": self.plant_state(plant),
            "last_problem": problem,
            "nodes": {ns.node: {
                "level": LEVELS.get(ns.level, "?"), "message": ns.message,
                "age_s": round(now - ns.received_s, 1), "stamp_s": ns.stamp_s,
                "prev_stamp_s": ns.prev_stamp_s if ns.prev_values is not None else None,
                "rates_hz": _rates(ns, now, lockstep and ns is not plant),
            } for ns in sorted(self.nodes.values(), key=lambda n: n.node)},
        }
        return out


#: counters shown as rates per node in ``seatstack top``
_RATE_KEYS = ("published", "steps", "commands", "states", "samples", "messages_written",
              "samples_published", "frames_rx")


def _rates(ns: NodeStatus, now_s: float, received: bool) -> dict[str, float]:
    """The :data:`_RATE_KEYS` rates of one node [Hz] (see NodeStatus.rate)."""
    out = {}
    for k in _RATE_KEYS:
        r = ns.rate(k, now_s, received)
        if r is not None:
            out[k] = r
    return out


def _lockstep_text(s: dict) -> str:
    """", lockstep 2.95x real time" (or "" in real time)."""
    if not s.get("lockstep"):
        return ""
    return f", lockstep {_fmt(s.get('real_time_factor'), '.2f')}x real time"


def _fmt(v, spec: str, unit: str = "", none: str = "-") -> str:
    return none if v is None else f"{v:{spec}}{unit}"


def plain_line(s: dict) -> str:
    """One line of the figures (for a log, or stderr that is not a terminal)."""
    drive = _fmt(s["drive_s"], ".1f")
    total = f"/{s['total_s']:.1f}" if s["total_s"] else ""
    dist = _fmt(s["distance_m"], ".0f", " m")
    held = _fmt(None if s["held_fraction"] is None else 100 * s["held_fraction"], ".2f", " %")
    problem = s["last_problem"]
    last = (f"; last {problem['level']} {problem['node']} ({problem['age_s']:.0f} s ago): "
            f"{problem['message']}" if problem else "")
    return (f"drive {drive}{total} s ({dist}) | state {_fmt(s['state_rate_hz'], '.1f')} Hz, "
            f"command {_fmt(s['command_rate_hz'], '.1f')} Hz{_lockstep_text(s)} | held "
            f"{held}, skipped {_fmt(s['samples_skipped'], '.0f')} | a_w "
            f"{_fmt(s['aw_rms'], '.3f')} m/s^2 "
            f"({s['comfort'] or '-'}) | plant {s['plant_state']}{last}")


_STYLE = {"OK": "green", "WARN": "yellow", "ERROR": "bold red", "STALE": "magenta"}


def render(s: dict, per_node: bool = False):
    """A ``rich`` renderable of the figures (and, with ``per_node``, one row per node)."""
    from rich.console import Group
    from rich.progress_bar import ProgressBar
    from rich.table import Table
    from rich.text import Text
    head = Table.grid(padding=(0, 2))
    head.add_column(justify="right", style="bold")
    head.add_column()
    drive = Text(f"{_fmt(s['drive_s'], '.1f')}" + (f" / {s['total_s']:.1f}" if s["total_s"]
                                                   else "") + " s   "
                 + _fmt(s["distance_m"], ".0f", " m")
                 + (f" / {s['total_m']:.0f} m" if s["total_m"] else ""))
    head.add_row("drive", drive)
    if s["total_s"] and s["drive_s"] is not None:
        head.add_row("", ProgressBar(total=s["total_s"],
                                     completed=min(s["drive_s"], s["total_s"]), width=40))
    head.add_row("rates", f"state {_fmt(s['state_rate_hz'], '.1f')} Hz   command "
                          f"{_fmt(s['command_rate_hz'], '.1f')} Hz{_lockstep_text(s)}")
    held = _fmt(None if s["held_fraction"] is None else 100 * s["held_fraction"], ".2f", " %")
    head.add_row("commands", f"held {held} ({_fmt(s['missed_steps'], '.0f')} steps)   "
                             f"skipped samples {_fmt(s['samples_skipped'], '.0f')}")
    head.add_row("comfort", f"a_w {_fmt(s['aw_rms'], '.3f')} m/s²   {s['comfort'] or '-'}")
    state = s["plant_state"]
    head.add_row("plant", Text(f"{s['plant'] or '-'}: {state}",
                               style="bold red" if "fail" in state else
                               "green" if state == "active" else "yellow"))
    problem = s["last_problem"]
    if problem:
        head.add_row("last", Text(f"{problem['level']} {problem['node']} ({problem['age_s']:.0f} "
                                  f"s ago): {problem['message']}",
                                  style=_STYLE.get(problem["level"], "")))
    if not per_node:
        return head
    nodes = Table(show_edge=False, header_style="bold")
    for col in ("node", "level", "age [s]", "rates [Hz]", "message"):
        nodes.add_column(col)
    for name, n in s["nodes"].items():
        rates = ", ".join(f"{k} {v:.1f}" for k, v in n["rates_hz"].items())
        nodes.add_row(name, Text(n["level"], style=_STYLE.get(n["level"], "")),
                      f"{n['age_s']:.1f}", rates, n["message"])
    return Group(head, nodes)

"""CPU time of the graph's processes, as a share of one core (no rclpy, Linux ``/proc``).

:class:`CpuSampler` reads ``utime + stime`` of whole processes (every thread, live or ended)
from ``/proc/<pid>/stat`` and turns two readings into ``% of one core`` over the wall time
between them: 100 % is one core busy the whole interval, 200 % both cores of a 2-core
machine. CPU seconds per wall second are robust to a noisy machine in a way latencies are
not: another job on the box slows a node down but does not make it use more CPU.

:func:`graph_processes` finds the node processes of a ``seatstack run`` launcher by their
command line (``python -m <module> --ros-args ...``), so a benchmark can measure the
launcher and each node it started.

Examples
--------
>>> s = CpuSampler({"me": os.getpid()})            # doctest: +SKIP
>>> a = s.mark(); time.sleep(1.0); s.percent(a)    # doctest: +SKIP
{'me': 0.3}
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["DRIVE_END_TEXTS", "CLK_TCK", "cpu_seconds", "Mark", "CpuSampler", "cpu_percent", "graph_processes",
           "node_name_of", "rss_mb", "DriveCpuWatch", "TARGETS_PERCENT"]

#: Targets for the nodes around the loop, % of one core during a drive (plant and controller
#: have none: they are the loop).
TARGETS_PERCENT = {"road_profile": 3.0, "comfort_monitor": 8.0, "recorder": 12.0}

#: Clock ticks per second of ``/proc/<pid>/stat`` times (100 on Linux: 10 ms resolution).
CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def cpu_seconds(pid: int, tid: int | None = None) -> float | None:
    """CPU time (user + system) the process ``pid`` has used [s], all its threads (or only
    its thread ``tid``); None if gone."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError:
        return None
    # the command name (field 2) may hold spaces or parentheses: split after its last ')'
    fields = raw[raw.rindex(b")") + 2:].split()
    # fields[0] is field 3 (state); utime and stime are fields 14 and 15
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


@dataclass(frozen=True)
class Mark:
    """One reading: ``time.monotonic()`` [s] and CPU seconds per name (None: process gone)."""

    t_s: float
    cpu_s: dict[str, float | None]


class CpuSampler:
    """CPU share of some named processes between readings.

    Parameters
    ----------
    pids : mapping of str to int
        Name -> process id.
    """

    def __init__(self, pids: Mapping[str, int], tids: Mapping[str, int] | None = None) -> None:
        self.pids = dict(pids)
        self.tids = dict(tids or {})    # name -> thread id: only that thread of the process

    def mark(self) -> Mark:
        """Read every process's CPU time now."""
        return Mark(time.monotonic(), {n: cpu_seconds(p, self.tids.get(n))
                                       for n, p in self.pids.items()})

    @staticmethod
    def between(a: Mark, b: Mark) -> dict[str, float | None]:
        """% of one core per name from reading ``a`` to the later reading ``b`` (None if a
        process was gone at either reading or no time passed)."""
        dt = b.t_s - a.t_s
        out: dict[str, float | None] = {}
        for name, c0 in a.cpu_s.items():
            c1 = b.cpu_s.get(name)
            out[name] = (None if c0 is None or c1 is None or dt <= 0
                         else 100.0 * (c1 - c0) / dt)
        return out

    def percent(self, since: Mark) -> dict[str, float | None]:
        """% of one core per name from ``since`` to now."""
        return self.between(since, self.mark())


_PAGE_MB = (os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096) / 2**20


def rss_mb(pid: int) -> float | None:
    """Resident memory of the process ``pid`` [MiB]; None if gone."""
    try:
        with open(f"/proc/{pid}/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE_MB
    except (OSError, IndexError, ValueError):
        return None


def cpu_percent(pids: Mapping[str, int], interval_s: float) -> dict[str, float | None]:
    """% of one core each process used over the next ``interval_s`` seconds (blocks)."""
    s = CpuSampler(pids)
    a = s.mark()
    time.sleep(interval_s)
    return s.percent(a)


def node_name_of(cmdline: list[str], modules: Mapping[str, str]) -> str | None:
    """The node name of a ``python -m <module> ...`` command line (``modules``: module ->
    name), or None."""
    for i, arg in enumerate(cmdline[:-1]):
        if arg == "-m":
            return modules.get(cmdline[i + 1])
    return None


def graph_processes(launcher_pid: int, modules: Mapping[str, str]) -> dict[str, int]:
    """``{node name: pid}`` of the node processes the launcher ``launcher_pid`` started.

    ``modules`` maps a node's python module to its name (e.g. from
    :data:`seatstack.launch.graph.NODES`). The nodes are the launcher's direct children
    (each in its own session, so not found by process group).
    """
    import psutil
    out: dict[str, int] = {}
    try:
        children = psutil.Process(launcher_pid).children()
    except psutil.NoSuchProcess:
        return out
    for child in children:
        try:
            name = node_name_of(child.cmdline(), modules)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        if name is not None:
            out[name] = child.pid
    return out


#: what a plant logs at the end of its drive (the simulator, the CANopen driver; the UDP
#: driver when its device reports the end)
DRIVE_END_TEXTS = ("drive complete", "reports the end of the drive")


class DriveCpuWatch(threading.Thread):
    """CPU of a launcher's node processes over the stepping phase of one drive (a thread).

    Waits for the plant's ``graph complete: stepping`` line in ``plant_log``, finds the node
    processes (:func:`graph_processes`), reads them ``settle_s`` later (start-up over) and
    again at the plant's ``drive complete``: :attr:`cpu_percent`. It goes on reading each
    process until it exits, so :attr:`work_percent` is everything it did from the first
    reading on, per second of the window: a node starved during the drive (nice +10 on a busy
    machine) catches up afterwards, and this counts it.

    Parameters
    ----------
    launcher_pid : int
        The process that started the nodes (they are its children).
    plant_log : Path
        The plant's log file (``<run>/logs/seat_sim.log``; ``composed.log`` composed).
    modules : mapping of str to str
        Node module -> name (:func:`graph_processes`).
    launcher_tid : int, optional
        Count only this thread of the launcher (its main thread, not this one's sampling).
    """

    def __init__(self, launcher_pid: int, plant_log, modules: Mapping[str, str], *,
                 launcher_tid: int | None = None, settle_s: float = 1.0,
                 period_s: float = 0.2, timeout_s: float = 600.0) -> None:
        super().__init__(name="drive-cpu-watch", daemon=True)
        from pathlib import Path
        self.launcher_pid = launcher_pid
        self.launcher_tid = launcher_tid
        self.plant_log = Path(plant_log)
        self.modules = dict(modules)
        self.settle_s = settle_s
        self.period_s = period_s
        self.timeout_s = timeout_s
        self.stop = threading.Event()
        self.pids: dict[str, int] = {}
        self.window_s: float | None = None
        self.window_t_s: tuple[float, float] | None = None   # its start, end (monotonic) [s]
        self.cpu_percent: dict[str, float | None] = {}
        self.work_percent: dict[str, float | None] = {}
        self.rss_mb: dict[str, float] = {}       # peak resident memory per process [MiB]

    def _log_has(self, text: str) -> bool:
        try:
            return text in self.plant_log.read_text(errors="replace")
        except OSError:
            return False

    def run(self) -> None:
        t_end = time.monotonic() + self.timeout_s
        while not self._log_has("graph complete: stepping"):
            if self.stop.wait(0.1) or time.monotonic() > t_end:
                return
        pids = graph_processes(self.launcher_pid, self.modules)
        pids["launcher"] = self.launcher_pid
        self.pids = pids
        sampler = CpuSampler(pids, {"launcher": self.launcher_tid} if self.launcher_tid
                             else None)
        if self.stop.wait(self.settle_s):
            return
        a = sampler.mark()
        last = dict(a.cpu_s)
        at_end = None
        while time.monotonic() < t_end:
            m = sampler.mark()
            for n, c in m.cpu_s.items():
                if c is not None:
                    last[n] = c
                    rss = rss_mb(pids[n])
                    if rss is not None and rss > self.rss_mb.get(n, 0.0):
                        self.rss_mb[n] = rss
            if at_end is None and any(self._log_has(t) for t in DRIVE_END_TEXTS):
                at_end = m
            nodes_left = any(c is not None for n, c in m.cpu_s.items() if n != "launcher")
            if (at_end is not None and not nodes_left) or self.stop.is_set():
                break
            time.sleep(self.period_s)
        if at_end is None:
            return
        self.window_s = at_end.t_s - a.t_s
        self.window_t_s = (a.t_s, at_end.t_s)
        self.cpu_percent = CpuSampler.between(a, at_end)
        # the launcher's work stops at the end of the drive (then it stops the graph)
        last["launcher"] = at_end.cpu_s.get("launcher")
        self.work_percent = {
            n: None if a.cpu_s[n] is None or last[n] is None or self.window_s <= 0
            else 100.0 * (last[n] - a.cpu_s[n]) / self.window_s for n in pids}

"""Is a silent plant a fault or the end of its drive? The controller's verdict, without ROS.

When no state has come for ``state_timeout_s`` the controller outputs u = 0. Whether that is
an ERROR depends on the plant's own last status on /diagnostics: a plant that finished its
drive says so (the simulator: ``sim_time_s >= drive_duration_s > 0``; the hardware driver:
the device flag ``DRIVE_COMPLETE`` in ``hw_flags``), and a plant that stops mid-drive says
nothing. :class:`StaleVerdict` holds a stale report until one of the two is known.
"""
from __future__ import annotations

import threading
from typing import Callable

from seat_common.interfaces import TOPICS

__all__ = ["PLANT_NODES", "END_OF_DRIVE_WAIT_S", "drive_end_text", "StaleVerdict",
           "PlantWatch", "controller_status"]

#: The plant nodes (the simulator, the hardware and CANopen drivers) whose status says the
#: drive ended.
PLANT_NODES = ("seat_sim", "seat_driver", "seat_canopen")
#: How long a stale state waits for the plant's word before it is an ERROR [s]: a plant
#: sends its last status right after its last state (the driver after flushing its samples);
#: a plant that stops mid-drive sends none, and a state that comes again decides at once.
END_OF_DRIVE_WAIT_S = 2.0


def drive_end_text(hardware_id: str, values: dict[str, str]) -> str | None:
    """``"drive ended: ..."`` if the plant status (its ``hardware_id`` and key-values) says
    that its drive has ended, else None."""
    try:
        end_s, t_s = float(values.get("drive_duration_s", 0)), float(values["sim_time_s"])
    except (KeyError, ValueError):
        end_s = t_s = 0.0
    done = (0 < end_s <= t_s
            or "DRIVE_COMPLETE" in values.get("hw_flags", "").split("|"))
    if not done:
        return None
    return (f"drive ended: {hardware_id.rsplit('/', 1)[-1]} finished its {t_s:g} s drive; "
            "output u = 0")


class StaleVerdict:
    """A stale state waiting for the plant's word: :meth:`open` when it begins, then
    :meth:`decide` until it returns a verdict."""

    def __init__(self, wait_s: float = END_OF_DRIVE_WAIT_S) -> None:
        self.wait_s = wait_s
        self.pending: tuple[float, float, dict] | None = None

    def open(self, now_s: float, age_s: float, counters: dict) -> None:
        """A stale state began at ``now_s`` [s, monotonic], ``age_s`` [s] after the last."""
        self.pending = (now_s, age_s, dict(counters))

    def decide(self, now_s: float, drive_ended: str | None, still_stale: bool,
               final: bool = False) -> tuple[str, str, dict] | None:
        """``(level, text, counters)`` once known, level "OK" (the drive ended: ``text`` is
        the plant's word) or "ERROR"; None while it waits. ERROR once states come again
        (``still_stale`` False), ``wait_s`` after it began, or at once with ``final``."""
        if self.pending is None:
            return None
        t0, age_s, counters = self.pending
        if drive_ended:
            self.pending = None
            return "OK", drive_ended, counters
        if final or not still_stale or now_s - t0 >= self.wait_s:
            self.pending = None
            return "ERROR", (f"stale state: no {TOPICS.state} for {age_s * 1e3:.0f} ms; "
                             "output u = 0"), counters
        return None


class PlantWatch:
    """The plant's word and a stale state waiting for it, shared by the loop thread and the
    status timer (thread-safe). ``take()`` returns the next pending /diagnostics message as
    ``(msg, info)`` or None (a polled subscription's ``take``); ``plant_ids`` are the plants'
    hardware ids; ``on_end(text)`` is called once when the plant says its drive ended."""

    def __init__(self, plant_ids, take: Callable, on_end: Callable[[str], None] | None = None,
                 wait_s: float = END_OF_DRIVE_WAIT_S) -> None:
        self._ids, self._take, self._on_end = set(plant_ids), take, on_end
        self._lock = threading.Lock()
        self._verdict = StaleVerdict(wait_s)
        self.drive_ended: str | None = None   # "drive ended: ..." while the plant says so

    def _poll(self) -> None:
        while (r := self._take()) is not None:
            for st in r[0].status:
                if st.hardware_id in self._ids:
                    text = drive_end_text(st.hardware_id, {kv.key: kv.value
                                                           for kv in st.values})
                    if text and not self.drive_ended and self._on_end is not None:
                        self._on_end(text)
                    self.drive_ended = text

    def open(self, now_s: float, age_s: float, counters: dict) -> None:
        """A stale state began (see :meth:`StaleVerdict.open`)."""
        with self._lock:
            self._verdict.open(now_s, age_s, counters)

    def verdict(self, now_s: float, still_stale: bool, final: bool = False):
        """The verdict on the waiting stale state, once known (:meth:`StaleVerdict.decide`)."""
        with self._lock:
            self._poll()
            return self._verdict.decide(now_s, self.drive_ended, still_stale, final)

    def state(self) -> tuple[str | None, bool]:
        """``(drive_ended, waiting)``: the plant's word, and whether a stale state waits."""
        with self._lock:
            self._poll()
            return self.drive_ended, self._verdict.pending is not None


def controller_status(*, active: bool, lifecycle: str, drive_ended: str | None,
                      stale: bool, waiting: bool, answered_any: bool, counters: dict,
                      law_name: str) -> tuple[str, str]:
    """The controller's periodic status ``(level, text)``, level "OK", "WARN" or "ERROR".
    Not yet active, or not yet asked (the bring-up) is OK: the plant's own status says
    whether it lacks a command (fail-passive is its ERROR)."""
    if not active:
        return "OK", f"lifecycle {lifecycle}: not answering states"
    if drive_ended:
        return "OK", drive_ended
    if stale and waiting:
        return "WARN", (f"no {TOPICS.state}; output u = 0; waiting for the plant's status "
                        "(the end of the drive, or a stale state)")
    if stale:
        return "ERROR", f"stale state: no {TOPICS.state}; output u = 0"
    if not answered_any:
        return "OK", f"waiting for {TOPICS.state}"
    if counters["state_nonfinite"] or counters["state_malformed"] or counters["state_frame"]:
        return "WARN", ("running; non-finite states were answered with u = 0, malformed or "
                        "wrong-frame ones dropped")
    return "OK", f"running {law_name}"

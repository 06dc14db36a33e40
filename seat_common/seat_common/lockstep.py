"""Lockstep (simulated time) constants shared by the plants (simulator, driver + emulator)
and their status readers; no rclpy."""
from __future__ import annotations

from .interfaces import TOPICS
from .paramspec import ParamSpec

__all__ = ["LOCKSTEP_FLUSH_STEPS", "LOCKSTEP_FLUSH_S", "LOCKSTEP_CLOCK_PARAM",
           "LOCKSTEP_STALL_S", "LOCKSTEP_WAIT_ROAD", "LOCKSTEP_WAIT_ANSWER",
           "LOCKSTEP_WAIT_READERS", "LOCKSTEP_WAIT_DEVICE"]

#: lockstep (simulator, or driver + emulator): every this many steps the plant waits until
#: its reliable readers have caught up (well below the 2000 samples of history each 1 kHz
#: publisher keeps, so a starved recorder never loses a sample) ...
LOCKSTEP_FLUSH_STEPS = 250
#: ... at most this long [s] (a reader that does not catch up in that time is dead or hung:
#: the drive goes on, counted in lockstep_flush_timeouts, and that reader loses samples)
LOCKSTEP_FLUSH_S = 60.0
#: lockstep: the plant publishes /clock every this much simulated time [s], and whenever it
#: stops to wait; each message wakes the executor of every node on use_sim_time (0.5-1 ms of
#: CPU each on the 2-core bench box): one per step cost the graph 4 ms of CPU per step, more
#: than all the rest (a 10 s drive, 6.1 -> 2.1 ms per step with 10 ms). 50 ms keeps the
#: timers of those nodes (the monitor's 100 ms, the controller's 1 s) on their periods.
LOCKSTEP_CLOCK_PARAM = ParamSpec(
    "clock_period_s", 0.05, "lockstep: publish /clock every this much simulated time (whole "
    "steps; 0 = every step), and whenever the plant stops to wait", "s", lo=0.0, hi=1.0)
#: lockstep: a wait of the plant this long [s] is a stall, reported in its /diagnostics
#: (``lockstep_waiting_for``: one of the LOCKSTEP_WAIT_* texts)
LOCKSTEP_STALL_S = 1.0
LOCKSTEP_WAIT_ROAD = f"the road on {TOPICS.road}"
LOCKSTEP_WAIT_ANSWER = f"the controller's answer on {TOPICS.command}"
LOCKSTEP_WAIT_READERS = "its reliable readers' acknowledgements"
LOCKSTEP_WAIT_DEVICE = "the device's next sample"

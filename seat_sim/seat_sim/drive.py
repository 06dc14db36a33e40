"""One drive of the simulated plant, without ROS: the step, the catch-up after an overrun,
and the two clocks that pace it (the wall clock, or lockstep's simulated time).

The simulator node (``seat_sim.nodes.sim_node``) is the adapter: it implements
:class:`PlantPort` (the publishers, the command subscription, /clock) and hands the commands
it takes to :meth:`PlantDrive.offer`. The rules of the device (which command is applied,
the fail-passive timeout) are :class:`seat_sim.device.SeatDevice`'s.

Step k -> k+1 applies the command whose stamp equals the stamp of state k (fresh), else
holds the last one (a *missed* step); after ``command_timeout_s`` without a fresh command it
applies u = 0 (fail-passive). On an overrun the missed steps are integrated with the held
command (the physics stays exact), their records are published with their own stamps, and
the loop skips forward to the next deadline instead of catching up on the control path.
"""
from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from seat_common.deadline import wait_for_deadline
from seat_common.interfaces import TOPICS
from seat_common.lockstep import (LOCKSTEP_FLUSH_STEPS, LOCKSTEP_STALL_S,
                                  LOCKSTEP_WAIT_ANSWER, LOCKSTEP_WAIT_READERS,
                                  LOCKSTEP_WAIT_ROAD)
from seat_common.loop import LatencyRing

from .device import WINDOW_SAMPLES, SeatDevice, sample_of_stamp
from .road_ring import RoadRing

__all__ = ["PlantDrive", "PlantPort", "CATCH_UP_BUDGET", "plant_status", "graph_missing"]

#: Share [-] of the time an overrun's catch-up makes up (its missed periods) that publishing
#: their samples may take; past it only their records go out (see PlantDrive.catch_up).
CATCH_UP_BUDGET = 0.5
_LAT_RING = WINDOW_SAMPLES   # publish times kept: a command may answer one of these


class PlantPort(Protocol):
    """What a drive needs from its adapter (the simulator node)."""

    def publish_sensors(self, k: int, a: float, af: float, tyre_dyn: float) -> None:
        """Sample k's seat and floor specific force [m/s^2] and dynamic tyre force [N]."""

    def publish_state(self, k: int, x: np.ndarray, tyre_dyn: float) -> None:
        """State k (7,) [SI], published after its sensors."""

    def publish_applied(self, k: int, u: float, why: int, age_steps: int) -> None:
        """The plant's record of step k -> k+1: u [-], reason code, command age [steps]."""

    def report_fail_passive(self, age_steps: int) -> None:
        """A fail-passive event began: no fresh command for ``age_steps``."""

    def publish_clock(self, k: int) -> None:
        """Lockstep: /clock = the stamp of state k."""

    def take_commands(self) -> None:
        """Hand every pending command to :meth:`PlantDrive.offer`."""

    def wait_command(self, timeout_s: float) -> None:
        """Wait at most ``timeout_s`` [s] of wall time for a command to arrive."""

    def flush_readers(self) -> bool:
        """Wait until the reliable readers caught up; True if one did not in time."""

    def log(self, text: str, warn: bool = False) -> None:
        """An INFO (or WARN) line."""


class PlantDrive:
    """The drive: ``device`` (state, rules, sensors), the road, the counters, the stamps.

    ``dt_ns`` [ns] the step; ``max_steps`` the drive's length (0: until stopped);
    ``record_timing``: keep each step's wake time and command latency [ns] (``rec_*``).
    The adapter sets ``running`` False to stop, ``actuator_on`` for the lifecycle's command
    path; ``conflict`` (u = 0) is no longer set by the simulator, which refuses a stranger's
    commands instead (:class:`seat_common.publisher_pin.PublisherPin`).
    """

    def __init__(self, device: SeatDevice, dt_ns: int, max_steps: int = 0,
                 record_timing: bool = False, dt_s: float | None = None) -> None:
        self.device, self.rules = device, device.rules
        self.dt_ns, self.dt_s = int(dt_ns), (dt_ns * 1e-9 if dt_s is None else dt_s)
        self.max_steps = int(max_steps)
        self.road = RoadRing(self.dt_ns)
        self.counters = device.counters
        self.counters.update(published=0, overruns=0, overrun_steps=0, samples_skipped=0,
                             road_late=0, lockstep_timeouts=0, lockstep_flush_timeouts=0)
        self.stamp0_ns = 0
        self.k = -1                          # the newest sample published
        self.running = True
        self.actuator_on = False
        self.conflict = False
        self._inactive_seen = False
        self.inactive_from_step = -1         # the first step decided inactive, last time
        self.inactive_from_stamp_ns = 0      # ... and its stamp (that of state k)
        #: lockstep: what the loop waits for, since when (time.monotonic() [s]), or None
        self.waiting: tuple[str, float] | None = None
        self._pub_wall = np.zeros(_LAT_RING, dtype=np.int64)   # system-clock publish times
        self.latency = LatencyRing(_LAT_RING)
        n_rec = self.max_steps + 2 if (record_timing and self.max_steps) else 0
        self.rec_wake_ns = np.zeros(n_rec, dtype=np.int64)     # loop wake time per state k
        self.rec_lat_ns = np.full(n_rec, -1, dtype=np.int64)   # command latency of state k
        self.rec_why = np.full(n_rec, -1, dtype=np.int8)       # reason code of step k

    @classmethod
    def from_config(cls, cfg: dict) -> "PlantDrive":
        """The drive of a plant configured by ``cfg`` (the keys of the simulator node's
        parameters: the plant's, ``rate_hz``, ``command_timeout_s``, ``duration_s``,
        ``accel_noise_std``, ``accel_bias``, ``noise_seed``, ``timing_file``)."""
        from .params import BusSeatParams
        from .paramspec import PLANT_PARAMS
        dt_s = 1.0 / cfg["rate_hz"]
        timeout_steps = max(1, int(round(cfg["command_timeout_s"] / dt_s)))
        device = SeatDevice(BusSeatParams(**{s.name: cfg[s.name] for s in PLANT_PARAMS}),
                            dt_s, timeout_steps, accel_noise_std=cfg["accel_noise_std"],
                            accel_bias=cfg["accel_bias"], noise_seed=cfg["noise_seed"])
        max_steps = int(round(cfg["duration_s"] / dt_s)) if cfg["duration_s"] else 0
        return cls(device, int(round(1e9 * dt_s)), max_steps,
                   record_timing=bool(cfg.get("timing_file")), dt_s=dt_s)

    # ------------------------------------------------------------------ commands
    def stamp(self, k: int) -> tuple[int, int]:
        """``(sec, nanosec)`` of sample k."""
        return divmod(self.stamp0_ns + k * self.dt_ns, 1_000_000_000)

    def offer(self, stamp_ns: int, u: float, received_ns: int) -> None:
        """A command u [-] answering the sample of ``stamp_ns``, received at ``received_ns``
        (system clock [ns]): the device's rules accept or refuse it; its latency is kept."""
        j = sample_of_stamp(stamp_ns, self.stamp0_ns, self.dt_ns)
        if not self.rules.offer(j, u, self.k):
            return
        lat = received_ns - self._pub_wall[j % _LAT_RING]
        if j < self.rec_lat_ns.shape[0]:
            self.rec_lat_ns[j] = lat
        self.latency.add(lat)

    # ------------------------------------------------------------------ the step
    def start(self) -> None:
        """A new drive from rest on the first road sample: no earlier command applies."""
        self.device.start(self.road.z[0])
        self.rules.restart(0)

    def publish(self, port: PlantPort, k: int, zeta_m: float) -> None:
        """Sample k: the sensors of the current state over road ``zeta_m`` [m], then the
        state (whoever answers the state finds the sensor samples of the step delivered)."""
        self.k = k
        a, af, _stroke, tyre_dyn = self.device.sample(zeta_m)
        port.publish_sensors(k, a, af, tyre_dyn)
        self._pub_wall[k % _LAT_RING] = time.time_ns()   # latency is measured from here
        port.publish_state(k, self.device.x, tyre_dyn)
        self.counters["published"] += 1

    def step(self, port: PlantPort, k: int, sample: bool = True) -> int:
        """Step k -> k+1 with the command the device's rules select; publish the record and
        (if ``sample``) state k+1 with its sensors. Returns k + 1."""
        c = self.counters
        if self.road.late(k):
            c["road_late"] += 1
        zeta = self.road.at(k)
        events = c["fail_passive_events"]
        inactive = not self.actuator_on
        if inactive != self._inactive_seen:       # a transition: the loop's own record
            self._inactive_seen = inactive
            if inactive:
                self.inactive_from_step = k
                self.inactive_from_stamp_ns = self.stamp0_ns + k * self.dt_ns
        u, why, age = self.device.step(k, zeta, conflict=self.conflict, inactive=inactive)
        if c["fail_passive_events"] != events:
            port.report_fail_passive(age if age >= 0 else k)
        port.publish_applied(k, u, why, age)
        if k < self.rec_why.shape[0]:
            self.rec_why[k] = why
        k += 1
        if sample:   # late samples of an overrun keep their own stamps (see catch_up)
            self.publish(port, k, self.road.sample_at(k))
        else:
            self.k = k
            c["samples_skipped"] += 1
        return k

    def catch_up(self, port: PlantPort, k: int, n_steps: int, start_ns: int) -> int:
        """After an overrun: integrate all ``n_steps`` steps from k (the physics stays exact)
        and publish each step's record; publish the samples of the missed steps while the
        catch-up has spent less than ``CATCH_UP_BUDGET`` of the ``n_steps - 1`` periods it
        makes up (from ``start_ns``). The newest sample always goes out. So each catch-up at
        least halves the lag behind the wall clock. Returns the new k (<= ``max_steps``)."""
        budget_ns = start_ns + int(CATCH_UP_BUDGET * (n_steps - 1) * self.dt_ns)
        for i in range(n_steps):
            if self.max_steps and k >= self.max_steps:
                break
            last = i == n_steps - 1 or (self.max_steps and k + 1 >= self.max_steps)
            k = self.step(port, k, last or time.monotonic_ns() < budget_ns)
        return k

    def done(self, k: int) -> bool:
        return bool(self.max_steps) and k >= self.max_steps

    def _log_complete(self, port: PlantPort, k: int) -> None:
        port.log(f"drive complete: {k} steps; " + ", ".join(
            f"{n}={v}" for n, v in self.counters.items()))

    # ------------------------------------------------------------------ real time
    def run_realtime(self, port: PlantPort, stamp0_ns: int, grace_s: float,
                     first_answer_wait_s: float) -> None:
        """Wall-clock real time: publish state 0, wait for its answer (a clean start, at
        most ``first_answer_wait_s``; 0 = do not wait), then sleep to each absolute deadline
        and apply what has arrived, waiting up to ``grace_s`` [s] for a late answer."""
        dt_ns, c = self.dt_ns, self.counters
        self.stamp0_ns = stamp0_ns
        self.publish(port, 0, self.road.z[0])
        self._await_first_answer(port, first_answer_wait_s)
        t0 = time.monotonic_ns()
        k = 0
        if self.rec_wake_ns.shape[0]:
            self.rec_wake_ns[0] = t0
        while self.running:
            now, n_steps = wait_for_deadline(t0 + (k + 1) * dt_ns, dt_ns)
            if k + 1 < self.rec_wake_ns.shape[0]:
                self.rec_wake_ns[k + 1] = now
            if n_steps > 1:                # overrun: integrate the missed steps, skip ahead
                c["overruns"] += 1
                c["overrun_steps"] += n_steps - 1
            port.take_commands()
            if self.rules.j != k and grace_s > 0.0:
                port.wait_command(grace_s)  # the answer is usually microseconds away
                port.take_commands()
            if n_steps == 1:
                k = self.step(port, k)
            else:
                k = self.catch_up(port, k, n_steps, time.monotonic_ns())
            if self.done(k):
                self._log_complete(port, k)
                break

    def _await_first_answer(self, port: PlantPort, wait_s: float) -> None:
        if wait_s <= 0.0:
            return
        t0 = time.monotonic()
        while self.rules.j < 0 and self.running and time.monotonic() - t0 < wait_s:
            port.wait_command(0.01)
            port.take_commands()
        if self.rules.j < 0:
            port.log(f"no answer to state 0 within {wait_s:g} s: the drive starts passive",
                     warn=True)
        else:
            port.log(f"state 0 answered after {(time.monotonic() - t0) * 1e3:.1f} ms: clock "
                     "started")

    # ------------------------------------------------------------------ lockstep
    def run_lockstep(self, port: PlantPort, stamp0_ns: int, wait_s: float,
                     clock_every: int) -> None:
        """Simulated time: step k -> k+1 as soon as the command answering state k has
        arrived, however long that takes on the wall clock.

        If no answer comes within ``wait_s`` [s] (a dead or stopped controller), the plant
        steps on without waiting, as the real-time loop would with no command: the last
        command held, then u = 0 once the command timeout of *simulated* time has passed; a
        fresh command resumes waiting. /clock goes out every ``clock_every`` steps and
        whenever the loop stops to wait for the road (the road node follows /clock) or for
        its readers (every ``LOCKSTEP_FLUSH_STEPS``). ``waiting`` says what it waits for.
        """
        c = self.counters
        n_rec = self.rec_wake_ns.shape[0]
        self.stamp0_ns = stamp0_ns
        k, silent = 0, False
        if n_rec:
            self.rec_wake_ns[0] = time.monotonic_ns()
        port.publish_clock(0)
        self.publish(port, 0, self.road.z[0])
        while self.running:
            if self.road.late(k):
                self._wait_road(port, k, wait_s)
            port.take_commands()
            if not silent and self.rules.j != k:
                silent = not self._wait_answer(port, k, wait_s)
                if silent:
                    c["lockstep_timeouts"] += 1
            elif silent and self.rules.j == k:
                silent = False
            if not self.running:
                break
            k = self.step(port, k)
            if k < n_rec:
                self.rec_wake_ns[k] = time.monotonic_ns()
            end, flush = self.done(k), k % LOCKSTEP_FLUSH_STEPS == 0
            if k % clock_every == 0 or end or flush:
                port.publish_clock(k)
            if flush:
                # flow control: faster than real time, a lagging recorder must not fall more
                # than the publishers' history behind (samples would be lost)
                self.waiting = (LOCKSTEP_WAIT_READERS, time.monotonic())
                if port.flush_readers():
                    c["lockstep_flush_timeouts"] += 1
                self.waiting = None
            if end:
                self._log_complete(port, k)
                break

    def _wait_road(self, port: PlantPort, k: int, wait_s: float) -> None:
        """The road node is behind: wait (the road node follows /clock, so it must see where
        the plant stands, again now and then: /clock is best effort)."""
        since = time.monotonic()
        self.waiting = (LOCKSTEP_WAIT_ROAD, since)
        port.publish_clock(k)
        deadline, again = since + wait_s, since + 0.1
        while self.road.late(k) and self.running:
            now = time.monotonic()
            if now >= deadline:
                break
            if now >= again:
                port.publish_clock(k)
                again = now + 0.1
            time.sleep(0.0005)
        self.waiting = None

    def _wait_answer(self, port: PlantPort, k: int, wait_s: float) -> bool:
        """Wait for the answer to state k; False if none came within ``wait_s``."""
        deadline = time.monotonic() + wait_s
        self.waiting = (LOCKSTEP_WAIT_ANSWER, time.monotonic())
        try:
            while self.rules.j != k and self.running:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    return False
                port.wait_command(min(left, 0.1))
                port.take_commands()
            return True
        finally:
            self.waiting = None

    # ------------------------------------------------------------------ status
    def status_values(self) -> dict:
        """The counters, the command latency percentiles [ms], where the drive stands."""
        return dict(self.counters, **self.latency.percentiles_ms(),
                    sim_time_s=max(self.k, 0) * self.dt_s,
                    drive_duration_s=self.max_steps * self.dt_s,     # 0: until stopped
                    inactive_from_step=self.inactive_from_step,
                    inactive_from_stamp_ns=self.inactive_from_stamp_ns)

    def save_timing(self, path: str) -> None:
        """The timing record (wake times, command latencies [ns] per state, the reason code
        of each step's applied command) and the counters, as an .npz at ``path`` (for
        ``seatstack bench``)."""
        np.savez(path, wake_ns=self.rec_wake_ns, latency_ns=self.rec_lat_ns,
                 why=self.rec_why, dt_ns=self.dt_ns, **dict(self.counters))

    def stall(self) -> tuple[str, float]:
        """Lockstep: ``(what, waited_s)`` if the plant has waited ``LOCKSTEP_STALL_S`` or
        more for one thing, else ``("", waited_s)``."""
        what, since = self.waiting or ("", 0.0)
        waited_s = time.monotonic() - since if what else 0.0
        return (what if waited_s >= LOCKSTEP_STALL_S else ""), waited_s


def plant_status(*, stranger: str, actuator_on: bool, lifecycle: str, stepping: bool,
                 fail_passive: bool, stalled: str, waited_s: float, started: bool,
                 counters: dict, command_topic: str) -> tuple[str, str]:
    """The plant's periodic status ``(level, text)``, level "OK", "WARN" or "ERROR";
    ``stranger``: the ERROR text while a foreign publisher is on the command topic."""
    if not actuator_on:
        return "WARN", (f"lifecycle {lifecycle}: command path off"
                        + (", applying u = 0" if stepping else ""))
    if fail_passive:
        return "ERROR", (f"stale command: no fresh {command_topic}; applying u = 0 "
                         "(fail-passive)")
    if stranger:
        return "ERROR", stranger
    if stalled:
        return ("WARN" if waited_s >= 5.0 else "OK",
                f"lockstep: stalled {waited_s:.0f} s, waiting for {stalled}")
    if not started:     # the start-up (its timeout is an ERROR of the node)
        return "OK", "waiting for road and controller"
    c = counters
    if (c["cmd_nan"] or c["cmd_foreign"] or c["cmd_frame"] or c["road_late"]
            or c["foreign_publisher"]):
        return "WARN", "running; bad or foreign commands or late road samples counted"
    return "OK", "running"


def graph_missing(road_hi: int, command_publishers: int, state_subscribers: int,
                  imu_subscribers: int, require_controller: bool, min_subscribers: int) -> str:
    """What the plant still waits for before its first step ("" = nothing): the road, the
    controller (a command publisher and a state subscriber) and ``min_subscribers`` readers
    of the state and the seat IMU."""
    if road_hi < 0:
        return f"road on {TOPICS.road}"
    ctrl = not require_controller or (command_publishers > 0 and state_subscribers > 0)
    if not ctrl or state_subscribers < min_subscribers or imu_subscribers < min_subscribers:
        return (f"controller on {TOPICS.command} and {min_subscribers} subscriber(s) on "
                f"{TOPICS.state} and {TOPICS.imu}")
    return ""

"""``seat_sim`` node: the hardware stand-in. Steps the plant at 1 kHz of simulated time, in
real time, on a dedicated thread that sleeps to absolute deadlines (as ros2_control does).

Subscribes: /road/profile (road chunks), /seat/actuator_cmd (u in [-1, 1]).
Publishes:  /seat/imu, /seat/state, /bus/tyre_force, /bus/floor_imu, /seat/applied (the
            command applied at every step, and why), /diagnostics. See docs/interfaces.md.

Step k -> k+1 applies the command whose stamp equals the stamp of state k (fresh), else holds
the last one (a *missed* step); after ``command_timeout_s`` without a fresh command it applies
u = 0 (fail-passive) and reports ERROR. On an overrun the missed steps are integrated with
the held command (the physics stays exact), their samples are published late with their own
stamps (the record stays complete), and the loop skips forward to the next deadline instead
of trying to catch up on the control path.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from seat_common.cdr import CdrError, RoadChunkReader
from seat_common.deadline import wait_for_deadline
from seat_common.interfaces import (CLOCK_QOS, CMD_NOTICE_PASSIVE, COMMAND_TIMEOUT_S,
                                    CONTROL_SUB, FRAME_BODY, FRAME_SEAT, LOCKSTEP_SUB,
                                    RECORDED_PUB, ROAD_QOS, TOPICS)
from seat_common.lifecycle import LIFECYCLE_PARAMS, ManagedNode
from seat_common.loop import LatencyRing, freeze_gc
from seat_common.messages import imu_template, state_template, tyre_template, vector_template
from seat_common.node import (ERROR, LOCKSTEP_CLOCK_PARAM, LOCKSTEP_FLUSH_S,
                              LOCKSTEP_FLUSH_STEPS, LOCKSTEP_STALL_S, LOCKSTEP_WAIT_ANSWER,
                              LOCKSTEP_WAIT_READERS, LOCKSTEP_WAIT_ROAD, OK, WARN, Diagnostics,
                              apply_rt_params, declare_params, flush_publishers, mark_finished,
                              qos_profile, run_node, unacknowledged)
from seat_common.paramspec import RT_PARAMS, ParamSpec
from seat_common.polling import PolledSubscription, SubscriptionWaiter
from seat_sim.device import WINDOW_SAMPLES, SeatDevice, sample_of_stamp
from seat_sim.kernels import warm_up
from seat_sim.model import FA, Z1, Z1D, Z2, Z2D, Z3, Z3D
from seat_sim.params import BusSeatParams
from seat_sim.paramspec import PLANT_PARAMS

__all__ = ["SimNode", "SIM_PARAMS", "main"]

SIM_PARAMS = PLANT_PARAMS + (
    ParamSpec("rate_hz", 1000.0, "plant step rate", "Hz", lo=10.0, hi=10000.0),
    ParamSpec("command_timeout_s", COMMAND_TIMEOUT_S,
              "apply u = 0 when no fresh command arrived for this long", "s", lo=0.0005,
              hi=1.0),
    ParamSpec("command_grace_s", 0.0005,
              "at a deadline, wait up to this long for the command answering the last state "
              "before holding the previous one (a missed step)", "s", lo=0.0, hi=0.0009),
    ParamSpec("duration_s", 0.0, "stop after this much simulated time (0 = until stopped)",
              "s", lo=0.0),
    ParamSpec("accel_noise_std", 0.0, "accelerometer white-noise standard deviation", "m/s^2",
              lo=0.0, hi=10.0),
    ParamSpec("accel_bias", 0.0, "accelerometer bias", "m/s^2", lo=-10.0, hi=10.0),
    ParamSpec("noise_seed", 0, "seed of the sensor-noise generator", "", lo=0),
    ParamSpec("frame_id", FRAME_SEAT, "frame of /seat/imu and /seat/state"),
    ParamSpec("wait_for_graph_s", 30.0,
              "wait this long for the road (and controller) before starting", "s", lo=0.0),
    ParamSpec("require_controller", True,
              "start stepping only once a command publisher and a state subscriber exist"),
    ParamSpec("first_answer_wait_s", 10.0,
              "real time: publish state 0 and start the clock only once its answer has come "
              "(a clean start), waiting at most this long (0 = do not wait)", "s", lo=0.0,
              hi=120.0),
    ParamSpec("timing_file", "",
              "write per-step wake times and command latencies to this .npz at the end "
              "(for `seatstack bench`; needs duration_s > 0)"),
    ParamSpec("lockstep", False,
              "simulated time: publish /clock and step k -> k+1 as soon as the command "
              "answering state k has arrived, not on the wall clock (seatstack run --lockstep)"),
    LOCKSTEP_CLOCK_PARAM,
    ParamSpec("lockstep_wait_s", 10.0,
              "lockstep: wall-clock time to wait for an answer before stepping on without it "
              "(the command timeout then runs in simulated time)", "s", lo=0.001, hi=60.0),
    ParamSpec("min_subscribers", 1,
              "start stepping only once /seat/state and /seat/imu each have this many "
              "subscribers (the launcher sets 2: controller or monitor, plus the recorder)",
              "", lo=0, hi=100),
) + RT_PARAMS + LIFECYCLE_PARAMS

_ROAD_RING = 1 << 17  # samples of road kept (131 s at 1 kHz)
_SAMPLE_HISTORY = 2000  # samples each 1 kHz publisher keeps for reliable readers (2 s)
#: Share [-] of the time an overrun's catch-up makes up (its missed periods) that publishing
#: their samples may take; past it only their records go out (see SimNode._catch_up).
CATCH_UP_BUDGET = 0.5
_LAT_RING = WINDOW_SAMPLES   # publish times kept: a command may answer one of these


class SimNode(ManagedNode):
    """The plant as a managed node: ``activate`` starts the drive (the first time, once the
    graph is complete) and enables the command path; ``deactivate`` applies u = 0 from the
    next step on (reason ``inactive`` in /seat/applied) while the physics steps on;
    ``cleanup`` ends the drive, and a new configure + activate starts a new one from rest."""

    def __init__(self) -> None:
        super().__init__("seat_sim")
        cfg = declare_params(self, SIM_PARAMS)
        self.cfg = cfg
        plant = {s.name: cfg[s.name] for s in PLANT_PARAMS}
        self.params = BusSeatParams(**plant)
        self.dt_s = 1.0 / cfg["rate_hz"]
        self.dt_ns = int(round(1e9 * self.dt_s))
        self.timeout_steps = max(1, int(round(cfg["command_timeout_s"] / self.dt_s)))
        self.device = SeatDevice(self.params, self.dt_s, self.timeout_steps,
                                 accel_noise_std=cfg["accel_noise_std"],
                                 accel_bias=cfg["accel_bias"], noise_seed=cfg["noise_seed"])
        self.rules = self.device.rules
        self.model = self.device.model
        self.max_steps = int(round(cfg["duration_s"] / self.dt_s)) if cfg["duration_s"] else 0
        warm_up()

        # The sample topics keep _SAMPLE_HISTORY samples for reliable readers that fall behind
        # (a starved recorder): a reader stalled for longer than the history loses samples for
        # good, because the writer no longer holds them when the reader asks again. Not more:
        # with a reader that does not acknowledge (SIGKILLed, until its lease ends), every
        # publish on a full history walks that reader's pending changes (Fast DDS
        # ReaderProxy::change_has_been_removed): with 10000 the plant's loop thread took 70 %
        # of a core and its executor 100 % in the fault suite.
        q = qos_profile(RECORDED_PUB)
        q.depth = _SAMPLE_HISTORY
        self.pub_imu = self.create_publisher(Imu, TOPICS.imu, q)
        self.pub_state = self.create_publisher(JointState, TOPICS.state, q)
        self.pub_tyre = self.create_publisher(WrenchStamped, TOPICS.tyre, q)
        self.pub_floor = self.create_publisher(Imu, TOPICS.floor_imu, q)
        self.pub_applied = self.create_publisher(Vector3Stamped, TOPICS.applied, q)
        self.diag = Diagnostics(self)
        # commands are taken by the loop thread itself at each deadline (see polling.py)
        # lockstep: the command subscription is reliable, so no answer is ever lost (the
        # plant waits for each one); real time: best effort depth 1, never a stale queue
        self.cmd_sub = PolledSubscription(self, Vector3Stamped, TOPICS.command,
                                          qos_profile(LOCKSTEP_SUB if cfg["lockstep"]
                                                      else CONTROL_SUB))
        if cfg["lockstep"]:
            from rosgraph_msgs.msg import Clock
            self.pub_clock = self.create_publisher(Clock, "/clock", qos_profile(CLOCK_QOS))
            self.clock_msg = Clock()
        self.road_reader = RoadChunkReader()
        self.create_subscription(JointTrajectory, TOPICS.road, self._on_road,
                                 qos_profile(ROAD_QOS), raw=True)

        # road ring buffer, indexed by sample k
        self.road = np.zeros(_ROAD_RING)
        self.road_hi = -1          # highest road index received (contiguous from 0)
        self._stamp0_ns = 0
        self._k = -1
        self._pub_wall = np.zeros(_LAT_RING, dtype=np.int64)  # system-clock publish times
        self.latency = LatencyRing(_LAT_RING)
        # the device's counters (steps, missed, fail-passive, refused commands, lost contact)
        # and the node's own
        self.counters = self.device.counters
        self.counters.update(published=0, overruns=0, overrun_steps=0, samples_skipped=0,
                             road_late=0,
                             cmd_received=0, cmd_frame=0, road_malformed=0, cmd_conflicts=0,
                             lockstep_timeouts=0, lockstep_flush_timeouts=0, cmd_notices=0)
        # optional timing record, preallocated (no allocation in the loop)
        n_rec = self.max_steps + 2 if (cfg["timing_file"] and self.max_steps) else 0
        self.rec_wake_ns = np.zeros(n_rec, dtype=np.int64)   # loop wake time per state k
        self.rec_lat_ns = np.full(n_rec, -1, dtype=np.int64)  # command latency for state k
        # the 1 kHz messages are published as pre-serialised CDR (seat_common.cdrtemplate)
        self.state_cdr = state_template(cfg["frame_id"])
        self.imu_cdr = imu_template(cfg["frame_id"], cfg["accel_noise_std"])
        self.floor_cdr = imu_template(FRAME_BODY, cfg["accel_noise_std"])
        self.applied_cdr = vector_template(cfg["frame_id"])
        self.tyre_cdr = tyre_template()
        self.exit_code = 0
        self.finished = False
        self._running = True
        self.actuator_on = False   # the command path (lifecycle: active)
        self._inactive_seen = False
        self.inactive_from_step = -1   # the first step decided inactive, last deactivation
        self.inactive_from_stamp_ns = 0  # ... and its stamp (that of state k)
        self._ending = False       # a cleanup is ending the drive: the node stays up
        # lockstep: what the loop waits for, and since when (time.monotonic() [s]), or None
        self.waiting: tuple[str, float] | None = None
        self.create_timer(1.0, self._publish_diagnostics)
        self.cmd_conflict = ""   # non-empty: more than one publisher on the command topic
        self.create_timer(0.1, self._check_command_publishers)
        self._thread = threading.Thread(target=self._loop, name="seat_sim_loop", daemon=True)
        self.get_logger().info(
            f"plant ready: dt={self.dt_s * 1e3:g} ms, command timeout {self.timeout_steps} steps"
            f", duration {cfg['duration_s'] or 'unbounded'} s")

    # ---------------------------------------------------------------- callbacks
    def _on_road(self, data: bytes) -> None:
        """A road chunk, as CDR bytes (no message object: a 100-point chunk is read in
        ~50 us instead of ~1.5 ms of deserialisation holding the GIL the loop needs)."""
        try:
            t_ns, z, has_z = self.road_reader.read(data)
        except CdrError as exc:
            self.counters["road_malformed"] += 1
            self.get_logger().warning(f"malformed chunk on {TOPICS.road} dropped: {exc}",
                                      throttle_duration_sec=5.0)
            return
        if t_ns.size == 0:
            return
        k0 = int(round(int(t_ns[0]) / self.dt_ns))
        for i in np.flatnonzero(has_z).tolist():
            zi = z[i]
            if not math.isfinite(zi):
                zi = self.road[(k0 + i - 1) % _ROAD_RING] if k0 + i > 0 else 0.0
            self.road[(k0 + i) % _ROAD_RING] = zi
        if k0 <= self.road_hi + 1:
            self.road_hi = max(self.road_hi, k0 + t_ns.size - 1)

    def _take_commands(self) -> None:
        """Drain the command queue (loop thread)."""
        take = self.cmd_sub.take
        while True:
            r = take()
            if r is None:
                return
            self._on_command(r[0], r[1]["received_timestamp"])

    def _on_command(self, msg: Vector3Stamped, received_ns: int) -> None:
        c = self.counters
        c["cmd_received"] += 1
        if msg.vector.x == CMD_NOTICE_PASSIVE:
            c["cmd_notices"] += 1   # the controller says it went passive: not an answer
            return
        if msg.header.frame_id != self.cfg["frame_id"]:
            c["cmd_frame"] += 1     # not a command for this seat's frame
            self.rules.refused += 1
            return
        s = msg.header.stamp
        j = sample_of_stamp(s.sec * 1_000_000_000 + s.nanosec, self._stamp0_ns, self.dt_ns)
        if not self.rules.offer(j, msg.vector.z, self._k):
            return
        lat = received_ns - self._pub_wall[j % _LAT_RING]
        if j < self.rec_lat_ns.shape[0]:
            self.rec_lat_ns[j] = lat
        self.latency.add(lat)

    def _check_command_publishers(self) -> None:
        """Two publishers on the command topic must not fight over the seat: while more than
        one exists the plant applies u = 0 and reports ERROR naming them."""
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name(TOPICS.command))
        if len(infos) > 1:
            names = ", ".join(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                                     for i in infos))
            if not self.cmd_conflict:
                self.counters["cmd_conflicts"] += 1
                self.cmd_conflict = names
                self.diag.publish(ERROR, f"{len(infos)} publishers on {TOPICS.command} ({names}):"
                                  " applying u = 0 until only one remains", dict(self.counters))
        elif self.cmd_conflict:
            self.cmd_conflict = ""
            self.get_logger().info("single command publisher again; resuming control")

    # ---------------------------------------------------------------- loop
    def on_spin_start(self) -> None:
        self.autostart()

    # ---------------------------------------------------------------- lifecycle
    def activate_node(self) -> None:
        self.actuator_on = True
        if self._ending:                           # a drive ended by cleanup: a new one
            self._join_drive()
            self._ending = False
            self._thread = threading.Thread(target=self._loop, name="seat_sim_loop",
                                            daemon=True)
        if not self._thread.is_alive() and self._thread.ident is None:
            self._running = True
            self._thread.start()

    def deactivate_node(self) -> None:
        self.actuator_on = False   # the loop decides every later step with u = 0, and
        # records the first of them (inactive_from_step)

    def cleanup_node(self) -> None:
        self._end_drive()

    def _end_drive(self) -> None:
        """End the drive but not the node (cleanup): ``_ending`` stays set until the next
        activate starts a new drive, so a loop still flushing when the join gives up cannot
        end the process either (``_finish``)."""
        self._ending = True
        self._running = False
        self._join_drive()

    def _join_drive(self) -> None:
        # the loop's end is bounded: its last flush waits at most 10 s (flush_publishers)
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=15.0)

    def _wait_for_graph(self) -> bool:
        deadline = time.monotonic() + self.cfg["wait_for_graph_s"]
        while self._running and time.monotonic() < deadline:
            road_ok = self.road_hi >= 0
            ctrl_ok = (not self.cfg["require_controller"]) or (
                self.count_publishers(TOPICS.command) > 0
                and self.pub_state.get_subscription_count() > 0)
            n = self.cfg["min_subscribers"]
            subs_ok = (self.pub_state.get_subscription_count() >= n
                       and self.pub_imu.get_subscription_count() >= n)
            if road_ok and ctrl_ok and subs_ok:
                return True
            time.sleep(0.01)
        if self._running:
            what = ("road on " + TOPICS.road if self.road_hi < 0 else
                    f"controller on {TOPICS.command} and {self.cfg['min_subscribers']} "
                    f"subscriber(s) on {TOPICS.state} and {TOPICS.imu}")
            self.get_logger().error(f"no {what} after {self.cfg['wait_for_graph_s']} s; exiting")
            self.diag.publish(ERROR, f"waiting for {what} timed out", {})
            self.exit_code = 3
        return False

    def _loop(self) -> None:
        applied = apply_rt_params(self, self.cfg, threading.get_native_id())
        if applied:
            self.get_logger().info("real-time settings: " + ", ".join(applied))
        if not self._wait_for_graph():
            self._finish()
            return
        time.sleep(0.2)  # let the last discovery handshakes settle before the first sample
        self.get_logger().info("graph complete: stepping")
        if self.cfg["freeze_gc"]:
            freeze_gc()
        self.device.start(self.road[0])
        self.rules.restart(0)         # a new drive: no command of an earlier one applies
        waiter = SubscriptionWaiter(self, [self.cmd_sub])
        if self.cfg["lockstep"]:
            self._run_lockstep(waiter)
        else:
            self._run_realtime(waiter)
        self._finish()

    def _run_realtime(self, waiter: SubscriptionWaiter) -> None:
        """Wall-clock real time: sleep to each absolute deadline, apply what has arrived."""
        dt_ns = self.dt_ns
        c = self.counters
        grace_s = self.cfg["command_grace_s"]
        self._stamp0_ns = self.get_clock().now().nanoseconds
        self._publish(0, self.road[0])
        self._await_first_answer(waiter)   # the clock starts with the controller answering
        t0 = time.monotonic_ns()
        k = 0
        if self.rec_wake_ns.shape[0]:
            self.rec_wake_ns[0] = t0
        while self._running:
            now, n_steps = wait_for_deadline(t0 + (k + 1) * dt_ns, dt_ns)
            if k + 1 < self.rec_wake_ns.shape[0]:
                self.rec_wake_ns[k + 1] = now
            if n_steps > 1:                # overrun: integrate the missed steps, skip ahead
                c["overruns"] += 1
                c["overrun_steps"] += n_steps - 1
            self._take_commands()
            if self.rules.j != k and grace_s > 0.0:
                waiter.wait(grace_s)       # the answer to state k is usually microseconds away
                self._take_commands()
            if n_steps == 1:
                k = self._step(k, t0)
            else:
                k = self._catch_up(k, t0, n_steps, time.monotonic_ns())
            if self.max_steps and k >= self.max_steps:
                self._log_complete(k)
                break

    def _await_first_answer(self, waiter: SubscriptionWaiter) -> None:
        """Wait (at most ``first_answer_wait_s`` of wall time) until the answer to state 0 has
        arrived, so that step 0 applies a fresh command rather than the start-up's u = 0."""
        wait_s = self.cfg["first_answer_wait_s"]
        if wait_s <= 0.0 or not self.cfg["require_controller"]:
            return
        t0 = time.monotonic()
        while self.rules.j < 0 and self._running and time.monotonic() - t0 < wait_s:
            waiter.wait(0.01)
            self._take_commands()
        took_ms = (time.monotonic() - t0) * 1e3
        if self.rules.j < 0:
            self.get_logger().warning(f"no answer to state 0 within {wait_s:g} s: the drive "
                                      "starts passive")
        else:
            self.get_logger().info(f"state 0 answered after {took_ms:.1f} ms: clock started")

    def _run_lockstep(self, waiter: SubscriptionWaiter) -> None:
        """Simulated time (``lockstep``): the plant owns /clock and steps k -> k+1 as soon as
        the command answering state k has arrived, however long that takes on the wall clock.

        If no answer comes within ``lockstep_wait_s`` (a dead or stopped controller), the
        plant steps on without waiting, exactly as the real-time loop would with no command:
        the last command held, then u = 0 once ``command_timeout_s`` of *simulated* time has
        passed (a fail-passive event); a fresh command resumes waiting.

        /clock goes out every ``clock_period_s`` of simulated time and whenever the loop stops
        to wait for the road (the road node follows /clock) or for its readers, so the nodes
        on use_sim_time see where the plant stands while it waits. ``waiting`` says what it
        waits for; a wait of LOCKSTEP_STALL_S or more is a stall in /diagnostics.
        """
        c = self.counters
        wait_s = self.cfg["lockstep_wait_s"]
        clock_every = max(1, int(round(self.cfg["clock_period_s"] / self.dt_s)))
        n_rec = self.rec_wake_ns.shape[0]
        self._stamp0_ns = time.time_ns()
        t0 = time.monotonic_ns()
        k = 0
        silent = False
        if n_rec:
            self.rec_wake_ns[0] = t0
        self._publish_clock(0)
        self._publish(0, self.road[0])
        while self._running:
            if k > self.road_hi:                        # the road node is behind: wait
                since = time.monotonic()
                self.waiting = (LOCKSTEP_WAIT_ROAD, since)
                # the road node follows /clock: it must see where the plant stands (and
                # again now and then: /clock is best effort)
                self._publish_clock(k)
                deadline, again = since + wait_s, since + 0.1
                while k > self.road_hi and self._running:
                    now = time.monotonic()
                    if now >= deadline:
                        break
                    if now >= again:
                        self._publish_clock(k)
                        again = now + 0.1
                    time.sleep(0.0005)
                self.waiting = None
            self._take_commands()
            if not silent and self.rules.j != k:
                since = time.monotonic()
                deadline = since + wait_s
                self.waiting = (LOCKSTEP_WAIT_ANSWER, since)
                while self.rules.j != k and self._running:
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        silent = True
                        c["lockstep_timeouts"] += 1
                        break
                    waiter.wait(min(left, 0.1))
                    self._take_commands()
                self.waiting = None
            elif silent and self.rules.j == k:
                silent = False
            if not self._running:
                break
            k = self._step(k, t0)
            if k < n_rec:
                self.rec_wake_ns[k] = time.monotonic_ns()
            end = self.max_steps and k >= self.max_steps
            flush = k % LOCKSTEP_FLUSH_STEPS == 0
            if k % clock_every == 0 or end or flush:
                self._publish_clock(k)
            if flush:
                # flow control: running faster than real time, a lagging recorder must not
                # fall more than the publishers' history behind (samples would be lost)
                self.waiting = (LOCKSTEP_WAIT_READERS, time.monotonic())
                if flush_publishers(self._sample_pubs(), timeout_s=LOCKSTEP_FLUSH_S):
                    c["lockstep_flush_timeouts"] += 1
                self.waiting = None
            if end:
                self._log_complete(k)
                break

    def _sample_pubs(self) -> list:
        return [self.pub_state, self.pub_imu, self.pub_applied, self.pub_floor, self.pub_tyre]

    def _log_complete(self, k: int) -> None:
        self.get_logger().info(f"drive complete: {k} steps; " + ", ".join(
            f"{n}={v}" for n, v in self.counters.items()))

    def _catch_up(self, k: int, t0_ns: int, n_steps: int, start_ns: int) -> int:
        """After an overrun: integrate all ``n_steps`` steps from k (the physics stays exact)
        and publish each step's record; publish the samples of the missed steps while the
        catch-up has spent less than ``CATCH_UP_BUDGET`` of the ``n_steps - 1`` periods it
        makes up (counted from ``start_ns``, when it starts). The newest sample always goes
        out. Skipped
        samples are counted in ``samples_skipped``.

        So each catch-up at least halves the lag: without the budget, a step with its five
        publishes could cost more than a period on a loaded machine, and the lag behind the
        wall clock would grow with each catch-up. Returns the new k (at most ``max_steps``).
        """
        budget_ns = start_ns + int(CATCH_UP_BUDGET * (n_steps - 1) * self.dt_ns)
        for i in range(n_steps):
            if self.max_steps and k >= self.max_steps:
                break
            last = i == n_steps - 1 or (self.max_steps and k + 1 >= self.max_steps)
            k = self._step(k, t0_ns, last or time.monotonic_ns() < budget_ns)
        return k

    def _step(self, k: int, t0_ns: int, sample: bool = True) -> int:
        """Step k -> k+1 with the command the device's rules select; publish the record and
        (if ``sample``) state k+1 with its sensors. Returns k + 1."""
        c = self.counters
        if k > self.road_hi:
            c["road_late"] += 1
            zeta = self.road[self.road_hi % _ROAD_RING] if self.road_hi >= 0 else 0.0
        else:
            zeta = self.road[k % _ROAD_RING]
        events = c["fail_passive_events"]
        inactive = not self.actuator_on
        if inactive != self._inactive_seen:       # a transition: the loop's own record
            self._inactive_seen = inactive
            if inactive:
                self.inactive_from_step = k
                self.inactive_from_stamp_ns = self._stamp0_ns + k * self.dt_ns
        u, why, age = self.device.step(k, zeta, conflict=bool(self.cmd_conflict),
                                       inactive=inactive)
        if c["fail_passive_events"] != events:
            self._report_fail_passive(age if age >= 0 else k)
        # the plant's own record of what it applied over step k -> k+1
        self._publish_applied(k, u, why, age)
        k += 1
        if sample:   # late samples of an overrun keep their own stamps (see _catch_up)
            self._publish(k, self.road[min(k, max(self.road_hi, 0)) % _ROAD_RING])
        else:
            self._k = k
            c["samples_skipped"] += 1
        return k

    def _publish_clock(self, k: int) -> None:
        """/clock = the stamp of state k (lockstep: the plant owns simulated time; published
        every ``clock_period_s`` and whenever the loop stops to wait, see _run_lockstep)."""
        clk = self.clock_msg
        clk.clock.sec, clk.clock.nanosec = divmod(self._stamp0_ns + k * self.dt_ns,
                                                  1_000_000_000)
        self.pub_clock.publish(clk)

    def _publish(self, k: int, zeta: float) -> None:
        """Sample k: the sensors of the current state over road elevation zeta [m]."""
        self._k = k
        x = self.device.x
        a, af, _stroke, tyre_dyn = self.device.sample(zeta)
        sec, nsec = divmod(self._stamp0_ns + k * self.dt_ns, 1_000_000_000)
        # the accelerometers first, the state last: whoever answers the state finds the
        # sensor samples of the same step already delivered
        self.pub_imu.publish(self.imu_cdr.encode(sec, nsec, a))
        self.pub_floor.publish(self.floor_cdr.encode(sec, nsec, af))
        self.pub_tyre.publish(self.tyre_cdr.encode(sec, nsec, tyre_dyn))
        state = self.state_cdr.encode(sec, nsec, x[Z1], x[Z2], x[Z3], x[Z1D], x[Z2D], x[Z3D],
                                      x[FA], 0.0, tyre_dyn)
        self._pub_wall[k % _LAT_RING] = time.time_ns()   # latency is measured from here
        self.pub_state.publish(state)
        self.counters["published"] += 1

    def _publish_applied(self, k: int, u: float, why: int, age_steps: int) -> None:
        """/seat/applied for step k -> k+1: stamp of state k, u [-], reason code, age [steps]."""
        sec, nsec = divmod(self._stamp0_ns + k * self.dt_ns, 1_000_000_000)
        self.pub_applied.publish(self.applied_cdr.encode(sec, nsec, float(why),
                                                         float(age_steps), u))

    def _report_fail_passive(self, age_steps: int) -> None:
        self.diag.publish(
            ERROR,
            f"stale command: no fresh {TOPICS.command} for {age_steps * self.dt_s * 1e3:.1f} ms"
            " (timeout), applying u = 0 (fail-passive)",
            {"command_age_ms": age_steps * self.dt_s * 1e3, **self.counters})

    def _publish_diagnostics(self) -> None:
        c = self.counters
        values = dict(c)
        values.update(self.latency.percentiles_ms())
        values["sim_time_s"] = max(self._k, 0) * self.dt_s
        values["drive_duration_s"] = self.max_steps * self.dt_s     # 0: until stopped
        values["lifecycle"] = self.lifecycle_state
        values["inactive_from_step"] = self.inactive_from_step
        values["inactive_from_stamp_ns"] = self.inactive_from_stamp_ns
        stalled = ""
        if self.cfg["lockstep"]:
            # what a stalled plant waits for (always sent: a status keeps earlier values)
            what, since = self.waiting or ("", 0.0)
            waited_s = time.monotonic() - since if what else 0.0
            stalled = what if waited_s >= LOCKSTEP_STALL_S else ""
            if stalled == LOCKSTEP_WAIT_READERS:
                stalled += " of " + (", ".join(unacknowledged(self._sample_pubs())) or "-")
            values.update(lockstep=True, lockstep_waiting_for=stalled,
                          lockstep_waiting_s=round(waited_s, 1) if stalled else 0.0)
        if self.cmd_conflict:
            level, msg = ERROR, (f"several publishers on {TOPICS.command} ({self.cmd_conflict})"
                                 ": applying u = 0")
        elif not self.actuator_on:
            level, msg = WARN, (f"lifecycle {self.lifecycle_state}: command path off"
                                + (", applying u = 0" if self._thread.is_alive() else ""))
        elif self.rules.fail_passive:
            level, msg = ERROR, (f"stale command: no fresh {TOPICS.command}; applying u = 0 "
                                 "(fail-passive)")
        elif stalled:
            level = WARN if waited_s >= 5.0 else OK
            msg = f"lockstep: stalled {waited_s:.0f} s, waiting for {stalled}"
        elif self._k < 0:
            level, msg = WARN, "waiting for road and controller"
        elif c["cmd_nan"] or c["cmd_foreign"] or c["cmd_frame"] or c["road_late"]:
            level, msg = WARN, "running; bad or foreign commands or late road samples counted"
        else:
            level, msg = OK, "running"
        self.diag.publish(level, msg, values)

    def _finish(self) -> None:
        self._running = False
        if self.cfg["timing_file"] and self.rec_wake_ns.shape[0]:
            time.sleep(0.05)            # let the last commands arrive
            self._take_commands()
            np.savez(self.cfg["timing_file"], wake_ns=self.rec_wake_ns,
                     latency_ns=self.rec_lat_ns, dt_ns=self.dt_ns,
                     **{k: v for k, v in self.counters.items()})
        try:
            self._publish_diagnostics()
            # the recorder may lag behind: the drive's end must reach it before we exit
            late = flush_publishers(self._sample_pubs() + [self.diag.publisher])
            if late:
                self.get_logger().warning("not acknowledged by every reliable reader within "
                                          f"10 s: {', '.join(late)}")
        except Exception:
            pass
        if self._ending:
            self.get_logger().info("drive ended by cleanup")
            return
        mark_finished(self)    # run_node stops spinning and shuts down cleanly

    def on_exit(self) -> None:
        self._running = False
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
        self.cmd_sub.destroy()


def main(args=None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

"""Fault injection on the real graph: real processes, rclpy, Fast DDS, MCAP; no mocks.

Two graph runs, shared by the tests below (module-scoped fixtures):

* ``graph_run``: nodes started one by one, then, in turn: the controller SIGKILLed and
  restarted, a second controller joining and leaving, the monitor SIGKILLed and restarted,
  corrupted IMU samples and states injected, the simulator SIGKILLed and a new one started,
  corrupted commands injected (tests/inject.py), and finally the recorder SIGKILLed, so
  every assertion on this run reads a *recovered* bag.
* ``launcher_run``: ``seatstack run --lockstep`` on a D road with an aggressive sky-hook
  gain, interrupted with SIGINT (stroke guard + clean stop).

What the plant did is read from its own record, ``/seat/applied`` (docs/interfaces.md): for
every step the command it applied, why, and the age of that command. The recorder's copy of
the commands is used only for what the controllers *sent*; it can lack the last commands of
a SIGKILLed controller (a fact of DDS), the plant's record cannot. The record is checked
against the physics independently: the actuator force is a first-order lag, ``Fa[k+1] = a
Fa[k] + b u[k]``, so the command applied over each step also follows exactly from two
recorded states (seatstack.soak.bagcheck).

Nothing here asserts a figure that depends on how fast the machine is: the plant's rule
(which command, and u = 0 from exactly one command timeout on), exact values (the control
law's output, the clamp, the physics), counters, and what the fixture waited for. Where a
test needs a fault to have had an effect that depends on timing (an injected sample taken
by a best-effort reader, a command applied within the timeout), the fixture waits for it, or
the injector repeats it until the node under test reports it; the durations are printed as
figures, not asserted.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from inject import CMD_BURST_U, CMD_VALUES, BagStates, Graph  # noqa: E402

from seat_common.interfaces import (APPLIED_CONFLICT, APPLIED_FOREIGN, APPLIED_FRESH,  # noqa: E402
                                 APPLIED_HELD, APPLIED_PASSIVE, APPLIED_REFUSED,
                                 RECORDED_TOPICS, TOPICS)
from seat_sim.params import TABLE1  # noqa: E402
from seatstack.launch.graph import RunOptions  # noqa: E402
from seatstack.soak import (ActuatorModel, applied_commands, passive_trips,  # noqa: E402
                            rule_violations)

pytestmark = pytest.mark.ros

SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
INJECT = str(Path(__file__).with_name("inject.py"))
MODEL = ActuatorModel.from_params(TABLE1, 1e-3)
DT = 1_000_000
TIMEOUT_STEPS = 10          # command_timeout_s = 10 ms at 1 kHz
KA = TABLE1.ka
TOL = 1e-9
#: steps that applied a command (the fresh one, or the one held)
APPLYING = (APPLIED_FRESH, APPLIED_HELD, APPLIED_REFUSED, APPLIED_FOREIGN)
#: steps that applied a command (fresh or held: not passive, not conflict) the plant must
#: count on /diagnostics before a phase that follows a restart goes on: "control resumed"
#: is then something the fixture saw, not a hope about the scheduling
RESUMED_STEPS = 50
#: the topics the tests below read from the recorder's bag: the plant's state, record and
#: tyre force, the commands, the diagnostics and the monitor's metrics, and the seat IMU (the
#: plant steps once two readers matched it, the monitor and the recorder). The floor IMU,
#: stroke and weighted-acceleration topics (1 kHz each) are left out: nothing here reads
#: them, and they would make the bag that the tests rebuild and read twice half again larger
FAULT_BAG_TOPICS = [f"/{t}:{ty}" if not t.startswith("/") else f"{t}:{ty}"
                    for t, ty in RECORDED_TOPICS.items()
                    if t in (TOPICS.road, TOPICS.imu, TOPICS.state, TOPICS.command,
                             TOPICS.applied, TOPICS.tyre, TOPICS.diagnostics, TOPICS.aw_rms,
                             TOPICS.vdv, TOPICS.running_rms)]
#: the unbounded drive of the hand-started graphs (stopped by the test)
UNBOUNDED = {"seat_sim": {"duration_s": 0.0}, "road_profile": {"duration_s": 0.0},
             "recorder": {"topics": FAULT_BAG_TOPICS}}


def _now() -> int:
    return time.time_ns()


def _k(stamp_ns, t0_ns) -> np.ndarray:
    return (np.asarray(stamp_ns, dtype=np.int64) - t0_ns) // DT


def _seatstack(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*SEATSTACK, *args], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ))


def _applying(status: dict | None) -> int:
    """Steps the plant has counted that applied a command (the fresh one or the one held):
    every step is counted in ``steps``, the passive ones in ``fail_passive_steps``, those
    with a second publisher in ``conflict_steps`` (used as a difference over a stretch
    without a conflict)."""
    if status is None:
        return 0
    v = status["values"]
    return int(v.get("steps", 0)) - int(v.get("fail_passive_steps", 0)) \
        - int(v.get("conflict_steps", 0))


class Phase:
    """Records what each phase of a run did, or why it failed (the run goes on)."""

    def __init__(self) -> None:
        self.t: dict[str, int] = {}
        self.errors: dict[str, str] = {}
        self.data: dict[str, object] = {}

    def require(self, *names: str) -> None:
        for n in names:
            if n in self.errors:
                pytest.fail(f"phase {n!r} of the run failed: {self.errors[n]}")


def _print_times(ph: Phase) -> None:
    t = sorted(ph.t.items(), key=lambda kv: kv[1])
    if t:
        print("\nphases [s]: " + ", ".join(f"{k} {(v - t[0][1]) / 1e9:.1f}" for k, v in t)
              + (f"; errors {ph.errors}" if ph.errors else ""))


def _run_phase(ph: Phase, name: str, fn) -> None:
    try:
        fn()
    except Exception as exc:  # keep the run going; the tests of this phase fail with it
        ph.errors[name] = f"{type(exc).__name__}: {exc}"


# ============================================================================ graph_run
#: IMU: the small blocks (each sample reaches the monitor: reliable, counted exactly), then
#: the burst (the monitor's reader keeps the newest 2000)
IMU_SMALL = [["nan", 20], ["inf", 20], ["frame", 20], ["future", 20], ["backwards", 20]]
IMU_BURST = [["burst", 10000]]
IMU_KEYS = {"nonfinite": ("nan", "inf"), "frame": ("frame",), "future": ("future",),
            "backwards": ("backwards",)}
STATE_PLAN = [["nan", 20], ["inf", 20], ["huge", 20], ["malformed", 20], ["frame", 20],
              ["future", 20], ["backwards", 20], ["burst", 10000]]
#: the controller's counters that confirm it took each kind (its state input is best effort
#: depth 1: any one injected state may be replaced by the next plant state before it is taken)
STATE_UNTIL = {"nan": ["lqr_controller", "state_nonfinite"],
               "malformed": ["lqr_controller", "state_malformed"],
               "frame": ["lqr_controller", "state_frame"]}
CMD_PLAN = [["valid", 60], ["pos5", 40], ["valid", 20], ["neg5", 40], ["valid", 20],
            ["nan", 30], ["valid", 20], ["inf", 20], ["ninf", 20], ["valid", 20],
            ["frame", 30], ["valid", 20], ["future", 20], ["backwards", 20], ["valid", 20],
            ["burst", 10000], ["valid", 80]]
#: the kinds the plant must have applied at least once (whether any one command is applied
#: depends on its arriving within the command timeout: the injector repeats until one is)
CMD_UNTIL_APPLIED = ["valid", "pos5", "neg5"]
#: commands that answer the state of their own stamp (future/backwards/burst do not)
OWN_STAMP = ("valid", "pos5", "neg5", "nan", "inf", "ninf", "frame")


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    """One graph, faults one after another (each phase records its times and data):

    1. controller SIGKILL, restart;  2. a second controller joins, then leaves;
    3. monitor SIGKILL, restart;  4. corrupted IMU samples;  5. corrupted states;
    6. simulator SIGKILL, a new one (and a new road: a new drive);
    7. the controller stopped, corrupted commands from an injector acting as controller;
    8. recorder SIGKILL: the bag read by every test is the *recovered* one.
    """
    root = tmp_path_factory.mktemp("faults") / "run"
    # normal scheduling (the graph at nice -10, Graph.NICE), not the real-time profile: what
    # is asserted here holds by design under any scheduling, and on a 2-core machine the
    # profile's SCHED_FIFO threads of plant and controller can take both cores from the
    # recorder (which then drops samples) and from a restarting controller
    # the LQR on absolute heights: a law without memory, so that every command can be checked
    # as the law's answer to the state it names, whatever the faults did to the controller's
    # history (a restart, injected states); the road-level reference is checked elsewhere
    opt = RunOptions(road="C", speed_kmh=60, controller="lqr", duration_s=20.0, seed=1,
                     rt=False, extra={"lqr_controller": {"level_corner_hz": 0.0}})
    g = Graph(root, opt, overrides=UNBOUNDED)
    ph = Phase()
    d = g.diag

    def inject(kind: str, plan, name: str, *extra: str) -> dict:
        log = root / f"{name}.json"
        p = g.script(name, kind, "--plan", json.dumps(plan), "--log", str(log), *extra)
        rc = p.wait(300)
        assert rc == 0, g.log_tail(name)
        return json.loads(log.read_text())

    def answering(since: int = 0, n: int = 300):
        return lambda: g.value(d.last("lqr_controller", since), "commands") >= n

    def resumed(base: dict | None, since: int, what: str, timeout_s: float = 300) -> dict:
        """Wait until the plant has counted RESUMED_STEPS steps that applied a command since
        status ``base`` (the timeout is a liveness bound)."""
        n0 = _applying(base)
        return g.wait(what, lambda: next(
            (s for s in reversed(d.of("seat_sim", since))
             if _applying(s) - n0 >= RESUMED_STEPS), None), timeout_s, need=("sim",))

    def controller_kill():
        ph.t["ctl_kill"] = g.kill("controller")
        g.wait("the plant's stale-command ERROR", lambda: any(
            s["level"] == 2 and "stale command" in s["message"]
            for s in d.of("seat_sim", ph.t["ctl_kill"])), 30, need=("sim",))
        time.sleep(0.3)
        ph.data["alive_after_ctl_kill"] = {n: g.alive(n) for n in
                                           ("sim", "road", "monitor", "recorder")}
        # the plant's counters from after the switch to u = 0 (the ERROR carries them): the
        # fresh steps counted from here on are the restarted controller's
        base = d.last("seat_sim")
        ph.t["ctl_restart"] = _now()
        g.start("controller")
        g.wait("the restarted controller answering", answering(ph.t["ctl_restart"], 500), 120,
               need=("controller", "sim"))
        resumed(base, ph.t["ctl_restart"], "the plant applying the restarted controller")
        ph.t["ctl_resumed"] = _now()

    def rogue():
        ph.data["ctl_at_rogue_start"] = d.last("lqr_controller")
        ph.t["rogue_start"] = _now()
        g.start("rogue", "-r", "__node:=rogue_controller", module=Graph.MODULES["controller"])
        ph.data["conflict_status"] = g.wait("the plant's foreign-publisher ERROR", lambda: next(
            (s for s in d.of("seat_sim", ph.t["rogue_start"])
             if s["level"] == 2 and "foreign publisher on" in s["message"]), None), 120,
            need=("rogue", "sim"))
        ph.data["rogue_status"] = g.wait("the second controller publishing", lambda: next(
            (s for s in d.of("rogue_controller") if g.value(s, "commands") >= 300), None),
            120, need=("rogue", "sim"))
        ph.data["ctl_in_conflict"] = d.last("lqr_controller")
        ph.t["rogue_stop"] = _now()
        ph.data["rogue_rc"] = g.stop("rogue")
        ph.t["rogue_gone"] = _now()
        single = g.wait("the plant back to one publisher", lambda: next(
            (s for s in d.of("seat_sim", ph.t["rogue_gone"])
             if "foreign publisher" not in s["message"]), None), 60, need=("sim",))
        ph.t["rogue_single"] = single["t_ns"]
        resumed(single, single["t_ns"], "the plant applying commands again")
        ph.t["rogue_done"] = _now()

    def monitor_kill():
        g.wait("monitor samples", lambda: g.value(d.last("comfort"), "samples") >= 2000,
               60, need=("monitor",))
        ph.t["mon_kill"] = g.kill("monitor")
        time.sleep(0.3)
        ph.data["comfort_before"] = {f.name: f.stat().st_size
                                     for f in (root / "comfort").glob("*.mcap")}
        ph.t["mon_restart"] = _now()
        g.start("monitor")
        g.wait("the restarted monitor", lambda: g.value(
            d.last("comfort", ph.t["mon_restart"]), "samples") >= 500, 120, need=("monitor",))
        ph.data["comfort_after"] = {f.name: f.stat().st_size
                                    for f in (root / "comfort").glob("*.mcap")}

    def imu():
        # the counters before (a status received before the first sample was sent), after
        # the small blocks (each sample is delivered: reliable, and the monitor's reader is
        # deeper than the 100 samples) and after the burst
        before = ph.data["mon_before"] = d.last("comfort")
        small = inject("imu", IMU_SMALL, "inject_imu")
        sent = small["sent"]
        want = {key: sum(sent.get(k, 0) for k in kinds) for key, kinds in IMU_KEYS.items()}
        ph.data["mon_small"] = g.wait("the monitor counting the small blocks", lambda: next(
            (s for s in reversed(d.of("comfort")) if all(
                _delta(before, s, f"dropped_{key}") >= n for key, n in want.items())), None),
            60, need=("monitor",))
        small_status = ph.data["mon_small"]
        burst = inject("imu", IMU_BURST, "inject_imu_burst")
        ph.data["imu"] = {"sent": {**sent, **burst["sent"]}}
        t = _now()
        # the burst cycles through the four kinds, so the newest samples the reader keeps
        # hold each of them: wait until each was counted and real samples are weighted again
        ph.data["mon_after"] = g.wait("the monitor counting the burst", lambda: next(
            (s for s in reversed(d.of("comfort", t)) if all(
                _delta(small_status, s, f"dropped_{key}") >= 1 for key in IMU_KEYS)
             and _delta(small_status, s, "samples") > 0), None), 60, need=("monitor",))

    def state():
        ph.data["ctl_before"] = d.last("lqr_controller")
        ph.t["state_start"] = _now()
        ph.data["state"] = inject("state", STATE_PLAN, "inject_state",
                                  "--until", json.dumps(STATE_UNTIL))
        ph.t["state_end"] = _now()
        ph.data["ctl_after"] = g.wait("controller status", lambda: d.last(
            "lqr_controller", ph.t["state_end"] + 200_000_000), 30, need=("controller",))

    def sim_kill():
        ph.data["sim_status_before_kill"] = d.last("seat_sim")
        ph.t["sim_kill"] = g.kill("sim")
        ph.data["stale_status"] = g.wait("the controller's stale-state ERROR", lambda: next(
            (s for s in d.of("lqr_controller", ph.t["sim_kill"])
             if s["level"] == 2 and "stale state" in s["message"]), None), 30,
            need=("controller",))
        time.sleep(0.3)
        ph.data["alive_after_sim_kill"] = {n: g.alive(n) for n in
                                           ("controller", "road", "monitor", "recorder")}
        # a new plant starts a new drive: it needs the road from its start, so the road node
        # is restarted with it (its transient-local history holds 30 s of road)
        g.stop("road")
        ph.t["sim_restart"] = _now()
        g.start("road")
        g.start("sim")
        g.wait_sim_time(1.5, since_ns=ph.t["sim_restart"], timeout_s=120)
        g.wait("the controller answering the new plant", lambda: next(
            (s for s in d.of("lqr_controller", ph.t["sim_restart"])
             if s["message"].startswith("running")), None), 60, need=("controller", "sim"))
        # a new process: its counters start at 0
        resumed(None, ph.t["sim_restart"], "the new plant applying the controller")
        ph.t["sim_resumed"] = _now()

    def cmd():
        ph.data["ctl_rc"] = g.stop("controller")          # the injector takes its place
        t = _now()
        ph.t["ctl_stop"] = t
        g.wait("the plant passive without a controller", lambda: next(
            (s for s in d.of("seat_sim", t) if "stale command" in s["message"]), None), 30,
            need=("sim",))
        ph.data["sim_before"] = d.last("seat_sim")
        ph.t["cmd_start"] = _now()
        ph.data["cmd"] = inject("cmd", CMD_PLAN, "inject_cmd",
                                "--until-applied", json.dumps(CMD_UNTIL_APPLIED))
        ph.t["cmd_end"] = _now()
        ph.data["sim_after"] = g.wait("plant status", lambda: d.last(
            "seat_sim", ph.t["cmd_end"] + 200_000_000), 30, need=("sim",))

    def recorder_kill():
        ph.data["alive_end"] = {n: g.alive(n) for n in ("sim", "road", "monitor", "recorder")}
        ph.data["sim_at_rec_kill"] = d.last("seat_sim")
        ph.t["rec_kill"] = g.kill("recorder")
        time.sleep(1.5)

    try:
        ph.t["start"] = _now()
        g.start_graph(need_sim_time_s=1.0)
        g.wait("the controller answering", answering(), need=("controller", "sim"))
        ph.t["graph_up"] = _now()
        for name, fn in (("controller_kill", controller_kill), ("rogue", rogue),
                         ("monitor_kill", monitor_kill), ("imu", imu), ("state", state),
                         ("sim_kill", sim_kill), ("cmd", cmd),
                         ("recorder_kill", recorder_kill)):
            if name == "cmd" and "sim_kill" in ph.errors:
                ph.errors[name] = "skipped: " + ph.errors["sim_kill"]
                continue
            _run_phase(ph, name, fn)
            if name == "rogue" and g.alive("rogue"):
                g.stop("rogue")           # a failed phase must not leave it fighting the rest
        ph.data["sim_status_end"] = d.last("seat_sim")
        ph.data["rc"] = {n: g.stop(n) for n in ("sim", "controller", "road", "monitor")}
        _print_times(ph)
    finally:
        g.stop_all()
    # (a liveness bound, not a figure: rebuilding a bag of ~10 minutes of 1 kHz topics takes
    # minutes on a loaded machine)
    ph.data["recover_graph"] = _seatstack("bag", "recover", str(root / "graph"), timeout=1200)
    ph.data["recover_comfort"] = _seatstack("bag", "recover", str(root / "comfort"),
                                            timeout=600)
    bag = BagStates(root / "graph")
    return g, ph, bag


# ------------------------------------------------------------------ the plant's record
_LAW: dict[int, np.ndarray] = {}


def _law_u(rec) -> np.ndarray:
    """The LQR law's command for every recorded state of ``rec`` (the graph's controller is
    the LQR on absolute heights: stateless, so its answer to a state is a function of that
    state)."""
    key = id(rec)
    if key not in _LAW:
        from seat_control.controllers import make_controller
        law = make_controller("lqr", level_corner_hz=0.0)
        _LAW[key] = np.array([law.command(x) for x in rec.x])
    return _LAW[key]


def _law_check(rec, mask, expected=None) -> tuple[int, int, list]:
    """Steps of ``mask`` that applied a command: the command applied must be the control
    law's output for the state it answered (k - age) -- an answer to anything else (an
    injected state, a corrupted command) would differ. ``expected`` maps the stamp of a state
    to a value that replaces the law there (the command injector's own answers). Returns
    (steps checked, steps whose answered state the recorder lost, mismatches)."""
    law = _law_u(rec)
    bad, lost, checked = [], 0, 0
    idx = np.flatnonzero(mask & np.isin(rec.why, APPLYING))
    for i in idx:
        j = int(rec.j[i])
        s = rec.t0 + j * DT
        if expected is not None and s in expected:
            want = expected[s]
        else:
            row = rec._row.get(j)
            if row is None:
                lost += 1
                continue
            want = law[row]
        checked += 1
        if not (isinstance(want, float) and abs(rec.u[i] - want) <= 1e-12):
            bad.append((int(rec.k[i]), j, float(rec.u[i]), want))
    return checked, lost, bad


def _decided(rec, k: int) -> int:
    """When the plant decided step k (its record's publish time), or of the first recorded
    step after it; the end of time after the last."""
    i = int(np.searchsorted(rec.k, k))
    return int(rec.pub[i]) if i < rec.k.size else 2**63 - 1


def _the_kill_trip(rec, t_restart_ns: int):
    """The switch to u = 0 after the controller's SIGKILL: the passive stretch the plant was
    in when the controller was restarted (the old one had been dead and timed out for 0.3 s
    by then, the new one was not running yet). By the plant's decisions, not the stamps."""
    trips = [t for t in passive_trips(rec.stamp, rec.why, rec.age, rec.u, t0_ns=rec.t0)
             if _decided(rec, t.k_onset) <= t_restart_ns
             < _decided(rec, t.k_onset + t.passive_steps)]
    assert len(trips) == 1, f"no single passive stretch spans the restart: {trips}"
    return trips[0]


def test_the_plants_record_follows_its_rule_and_the_physics(graph_run):
    """Every recorded step obeys the plant's command rule, and the command the record says
    was applied is the one the recorded actuator force shows (Fa[k+1] = a Fa[k] + b u[k])."""
    g, ph, bag = graph_run
    lines = []
    for seg in range(len(bag.segments())):
        rec = bag.record(seg)
        assert rec.k.size > 0, f"plant run {seg + 1}: no /seat/applied in the bag"
        bad = rule_violations(rec.why, rec.age, rec.u, TIMEOUT_STEPS)
        assert bad.size == 0, [(int(rec.k[i]), int(rec.why[i]), int(rec.age[i]),
                                float(rec.u[i])) for i in bad[:5]]
        ap = applied_commands(rec.t0 + rec.state_k * DT, rec.x[:, 6], MODEL)
        pos = np.searchsorted(rec.k, ap.k0)
        pos = np.minimum(pos, rec.k.size - 1)
        both = (ap.n == 1) & (rec.k[pos] == ap.k0)
        assert both.sum() > 0
        err = np.abs(ap.u[both] - rec.u[pos[both]])
        assert err.max() <= TOL, f"plant run {seg + 1}: the force shows another command " \
            f"than the record at k = {int(ap.k0[both][np.argmax(err)])} ({err.max():.3g})"
        lines.append(f"run {seg + 1}: {rec.k.size} steps recorded ({rec.holes()} lost), "
                     f"{int(both.sum())} checked against the force (max |du| "
                     f"{err.max():.1e})")
    print("\nthe plant's record: " + "; ".join(lines))


def test_controller_sigkill_plant_applies_zero_within_the_timeout(graph_run):
    g, ph, bag = graph_run
    ph.require("controller_kill")
    rec = bag.record(0)
    trip = _the_kill_trip(rec, ph.t["ctl_restart"])
    # u = 0 from exactly one command timeout after the state the held command answered (the
    # plant's rule; the record holds that step unless the recorder lost it, and then the
    # switch lies between the last step recorded before and this one) ...
    if trip.exact:
        assert trip.steps == TIMEOUT_STEPS, trip
    else:
        assert trip.steps_min <= TIMEOUT_STEPS <= trip.steps, trip
    # ... and on every step until a controller answered again; the command held until then
    # was the killed controller's answer to that state (the law's output)
    stretch = (rec.k >= trip.k_onset) & (rec.k < trip.k_onset + trip.passive_steps)
    assert np.all(rec.why[stretch] == APPLIED_PASSIVE) and np.all(rec.u[stretch] == 0.0)
    # (a command that reaches the plant already older than the timeout is taken, never
    # applied: the held command can only get newer, and stays at least the timeout old)
    js = rec.j[stretch]
    assert js[0] == trip.k_cmd and np.all(np.diff(js) >= 0), js
    assert np.all(rec.age[stretch] >= TIMEOUT_STEPS)
    held = np.isin(rec.why, APPLYING) & (rec.j == trip.k_cmd)
    if trip.exact:          # the step before the switch is recorded: it applied that command
        assert held.any(), "the record holds no step that applied the command held last"
    checked, _lost, bad = _law_check(rec, held)
    assert not bad, bad
    assert trip.resumed, "the plant did not leave u = 0 after the restart"
    onset_ms = (_decided(rec, trip.k_onset) - ph.t["ctl_kill"]) / 1e6
    ph.data["ctl_trip"] = trip
    # the command held last vs the recorder's copy of the commands: a SIGKILL can land after
    # a command reached the plant and before it reached the recorder (a fact of DDS)
    stamp_held = rec.t0 + trip.k_cmd * DT
    in_copy = bool(np.any((bag.cmd_stamp == stamp_held) & ~bag.cmd_notice))
    old_cmds = bag.cmd_stamp[(bag.cmd_log < ph.t["ctl_restart"]) & ~bag.cmd_notice]
    last_copy = int(_k(old_cmds.max(), rec.t0)) if old_cmds.size else trip.k_cmd
    gone = [s["t_ns"] for s in g.diag.of("graph: seat/actuator_cmd", ph.t["ctl_kill"])
            if int(s["values"]["publishers"]) == 0]
    ghost = f"; its publisher left the graph {(gone[0] - ph.t['ctl_kill']) / 1e9:.1f} s " \
        "after the kill" if gone else ""
    print(f"\ncontroller SIGKILL: u = 0 {trip.steps} steps after the state the held command "
          f"answered ({'exact' if trip.exact else 'bound'}), {onset_ms:+.0f} ms from the kill; "
          f"that command {'is' if in_copy else 'is not'} in the recorder's copy (its last "
          f"command there: {last_copy - trip.k_cmd:+d} steps){ghost}")
    # /diagnostics: the plant's ERROR naming the stale command, in the bag and live, with
    # the age the record shows
    # (the report of the event carries command_age_ms; the periodic status repeats the
    # ERROR while passive, without it)
    errs = [s for s in bag.diag_of("seat_sim") if s["level"] == 2
            and "stale command" in s["message"] and s["t_ns"] > ph.t["ctl_kill"]
            and "command_age_ms" in s["values"]]
    assert errs and "seat/actuator_cmd" in errs[0]["message"]
    assert float(errs[0]["values"]["command_age_ms"]) == pytest.approx(TIMEOUT_STEPS * 1.0)
    # road, plant, monitor and recorder kept running
    assert all(ph.data["alive_after_ctl_kill"].values()), ph.data["alive_after_ctl_kill"]
    for node in ("road_profile", "seat_sim", "comfort"):
        assert g.diag.of(node, ph.t["ctl_kill"] + 1_000_000_000), node


def test_restarted_controller_resumes_without_a_force_step(graph_run):
    g, ph, bag = graph_run
    ph.require("controller_kill")
    rec = bag.record(0)
    trip = _the_kill_trip(rec, ph.t["ctl_restart"])
    after = rec.k >= trip.k_onset + trip.passive_steps
    assert after.any(), "the record ends in the passive stretch after the kill"
    i0 = int(np.flatnonzero(after)[0])          # the first step that applied a command again
    assert rec.why[i0] in APPLYING
    # it answered a state the plant published after the new controller was started
    row = rec._row.get(int(rec.j[i0]))
    if row is not None:
        assert rec.state_pub[row] > ph.t["ctl_restart"]
    # the fixture waited until the plant had counted RESUMED_STEPS steps that applied a
    # command after the switch to u = 0, before the second controller came: the record
    # holds them, each the law's output for the state it answered (nothing carried over: no
    # stale state, no integrator in a restarted controller)
    window = after & rec.steps_of(0, ph.t["rogue_start"])
    applied = window & np.isin(rec.why, APPLYING)
    assert int(applied.sum()) + rec.holes(window) >= RESUMED_STEPS, int(applied.sum())
    checked, _lost, bad = _law_check(rec, window)
    assert checked >= 1 and not bad, bad[:5]
    # what the new controller sent (the recorder's copy) is the law's output too
    from seat_control.controllers import make_controller
    law = make_controller("lqr", level_corner_hz=0.0)
    new = (bag.cmd_log >= ph.t["ctl_restart"]) & (bag.cmd_log < ph.t["rogue_start"]) \
        & ~bag.cmd_notice
    sent = 0
    for s, u in zip(bag.cmd_stamp[new].tolist(), bag.cmd_u[new].tolist()):
        x = rec.state(int(_k(s, rec.t0)))
        if x is not None:
            assert abs(u - law.command(x)) < 1e-12, s
            sent += 1
    assert sent >= 1
    # no step beyond the normal range: the force cannot jump (a 30 ms lag), the command is
    # the law's; in the second after the restart both stay well inside the actuator's range
    nxt = after & (rec.k < rec.k[i0] + 1000)
    u_after = float(np.abs(rec.u[nxt]).max())
    sk = rec.state_k
    fa = rec.x[(sk >= rec.k[i0]) & (sk < rec.k[i0] + 1000), 6]
    fa_after = float(np.abs(fa).max()) if fa.size else 0.0
    before = np.isin(rec.why, APPLYING) & (rec.k < trip.k_onset)
    u_before = float(np.abs(rec.u[before]).max()) if before.any() else 0.0
    ph.data["restart"] = dict(steps=int(rec.k[i0] - trip.k_onset), u_first=float(rec.u[i0]))
    print(f"\nrestart: first command applied {int(rec.k[i0] - trip.k_onset)} steps after "
          f"u = 0 began, u = {rec.u[i0]:+.3f} (age {int(rec.age[i0])}); in the next second: "
          f"max |u| {u_after:.3f}, |Fa| {fa_after:.0f} N; before the kill: max |u| "
          f"{u_before:.3f}; {checked} applied and {sent} sent commands "
          f"= the law's output")
    assert fa_after < 0.8 * KA and u_after < 0.8


def test_second_controller_is_refused_and_control_goes_on(graph_run):
    """The plant pinned the controller it was brought up with: a second one's commands are
    refused (counted, reason foreign_publisher), an ERROR names it, and the pinned
    controller's commands go on being applied (the rule before: u = 0 while both exist)."""
    g, ph, bag = graph_run
    ph.require("rogue")
    rec = bag.record(0)
    st = ph.data["conflict_status"]
    assert "rogue_controller" in st["message"] and "lqr_controller" in st["message"], st
    errs = [s for s in bag.diag_of("seat_sim") if s["level"] == 2
            and "foreign publisher on seat/actuator_cmd" in s["message"]
            and s["t_ns"] > ph.t["rogue_start"]]
    assert errs, "no foreign-publisher ERROR on /diagnostics in the bag"
    # both were publishing: the second one counted its commands (the fixture waited for
    # 300), the first one kept answering
    assert g.value(ph.data["rogue_status"], "commands") >= 300
    assert g.value(ph.data["ctl_in_conflict"], "commands") > \
        g.value(ph.data["ctl_at_rogue_start"], "commands")
    # no step went passive for it; steps decided while the second one published were marked
    # foreign_publisher, and every step of that window applied a command of the law
    assert not np.any(rec.why == APPLIED_CONFLICT)
    window = rec.steps_of(ph.data["rogue_status"]["t_ns"], ph.t["rogue_stop"])
    foreign = rec.why == APPLIED_FOREIGN
    assert np.any(foreign & window), "no step of the record says foreign_publisher"
    assert np.all(np.isin(rec.why[window], APPLYING)), np.unique(rec.why[window])
    checked, _lost, bad = _law_check(rec, window)
    assert checked >= 1 and not bad, bad[:5]
    end = (ph.data.get("sim_status_before_kill") or ph.data["sim_status_end"])["values"]
    assert int(end["foreign_publisher"]) >= 1 and int(end["cmd_conflicts"]) >= 1
    assert int(end["conflict_steps"]) == 0
    seen = [s["t_ns"] for s in g.diag.of("graph: seat/actuator_cmd", ph.t["rogue_start"])
            if int(s["values"]["publishers"]) >= 2]
    detect = f"{(errs[0]['pub_ns'] - seen[0]) / 1e6:.0f} ms" if seen else "?"
    print(f"\nsecond controller: named {detect} after its publisher appeared; "
          f"{int(end['foreign_publisher'])} of its commands refused; "
          f"{int((foreign & window).sum())} recorded steps marked foreign_publisher, "
          f"none passive for it")


def test_monitor_sigkill_bag_recovers_and_a_restart_never_overwrites(graph_run):
    g, ph, bag = graph_run
    ph.require("monitor_kill")
    root = g.root
    rec = ph.data["recover_comfort"]
    assert rec.returncode == 0, rec.stderr
    assert "rebuilt" in rec.stdout
    # the restarted monitor logged to comfort_1; comfort/ was not touched until recovery
    assert ph.data["comfort_after"] == ph.data["comfort_before"]
    from seat_common.bag.reader import BagReader
    old = BagReader(root / "comfort")
    new = BagReader(root / "comfort_1")          # closed cleanly by SIGINT: no recovery
    assert (root / "comfort_1" / "metadata.yaml").exists()
    old_times = [m.log_time_ns for m in old.messages()]
    new_times = [m.log_time_ns for m in new.messages()]
    assert max(old_times) < ph.t["mon_kill"] < min(new_times)
    # recovered vs published (what the recorder saw the first monitor publish)
    got: dict[str, int] = {}
    for m in old.messages():
        got[m.topic] = got.get(m.topic, 0) + 1
    from seat_common.bag.reader import BagReader as R
    pub: dict[str, int] = {}
    for m in R(root / "graph").messages():
        if m.topic.startswith("/comfort/") and m.log_time_ns < ph.t["mon_kill"]:
            pub[m.topic] = pub.get(m.topic, 0) + 1
    lines = []
    for topic in ("/comfort/aw_rms", "/comfort/vdv", "/comfort/running_rms"):
        lines.append(f"{topic} {got.get(topic, 0)}/{pub[topic]}")
        assert 1 <= got.get(topic, 0) <= pub[topic] + 1
        # at most the open chunk (0.5 s of data) plus one flush period is lost, at 10 Hz
        assert pub[topic] - got.get(topic, 0) <= 15
    print("\nmonitor SIGKILL, recovered/published: " + ", ".join(lines))


def test_recorder_sigkill_bag_recovers_up_to_the_last_chunk(graph_run):
    g, ph, bag = graph_run
    ph.require("recorder_kill")
    rec = ph.data["recover_graph"]
    assert rec.returncode == 0, rec.stderr
    assert "rebuilt" in rec.stdout and "Traceback" not in rec.stderr
    # What the running plant had published is its own counter: states k = 0 .. published - 1
    # by its last status before the kill (what it published after that is not counted
    # here; the stamps would count by the wall clock, which a plant that overruns lags).
    # Recovered = what the bag holds.
    segs = bag.segments()
    lines, holes = [], 0
    for i, seg in enumerate(segs):
        k = np.sort(_k(bag.stamp[seg], int(bag.stamp[seg].min())))
        missing = int(k[-1] + 1 - k.size)
        holes += missing
        lines.append(f"plant run {i + 1}: {k.size} of {k[-1] + 1} states, {missing} missing")
    t0 = int(bag.stamp[segs[-1]].min())
    v = ph.data["sim_at_rec_kill"]["values"]
    published = int(v["published"]) + int(v.get("samples_skipped", 0))   # states k it made
    tail = published - (int(bag.stamp[segs[-1]].max()) - t0) // DT - 1
    ph.data["recorder_loss"] = {"tail": int(tail), "holes": holes, "runs": lines}
    print(f"\nrecorder SIGKILL: {'; '.join(lines)}; the tail lost with the open chunk: "
          f"{tail} of the {published} states the running plant had counted at its last "
          "status before the kill")
    # (how much the tail and the holes come to depends on the recorder keeping up with a
    # real-time plant: figures, printed above, not asserted; a lockstep drive loses none,
    # tests/test_graph_ros.py)
    total = sum(int(_k(bag.stamp[s].max(), bag.stamp[s].min())) + 1 for s in segs)
    print(f"  states missing inside the record: {holes} of {total}")
    # by design: the recovered bag is a valid MCAP bag that an independent reader (rosbags)
    # reads whole, message for message as ours, and it ends before the kill
    from rosbags.highlevel import AnyReader
    with AnyReader([g.root / "graph"]) as ar:
        n_rosbags = sum(1 for _ in ar.messages())
        end_ns = ar.end_time
    assert n_rosbags == sum(bag.topic_counts.values()) > 0
    assert end_ns <= ph.t["rec_kill"] + 1_000_000_000
    # the plant's other 1 kHz topics, recorded as well (reported: while a burst floods one
    # topic the recorder can fall behind on the others; see docs/safety.md)
    ph.data["recorder_loss"]["tyre_vs_state"] = bag.topic_counts["/bus/tyre_force"] - \
        bag.stamp.size
    print(f"  /bus/tyre_force: {bag.topic_counts['/bus/tyre_force']} samples for "
          f"{bag.stamp.size} states")


def _values(status: dict | None) -> dict:
    return {k: v for k, v in (status or {"values": {}})["values"].items()}


def _delta(before: dict | None, after: dict | None, key: str) -> int:
    return int(_values(after).get(key, 0)) - int(_values(before).get(key, 0))


def test_simulator_sigkill_controller_outputs_zero_and_resumes(graph_run):
    g, ph, bag = graph_run
    ph.require("sim_kill")
    st = ph.data["stale_status"]
    # the watchdog's own ERROR ("... for N ms") or, if the plant stalled just before the
    # kill and the watchdog fired then, the periodic status that still reports it
    assert st["message"].startswith("stale state: no seat/state"), st["message"]
    assert int(st["values"]["stale_events"]) >= 1, st["values"]
    assert all(ph.data["alive_after_sim_kill"].values()), ph.data["alive_after_sim_kill"]
    segs = bag.segments()
    assert len(segs) == 2, "expected two plant runs (before and after the restart)"
    first, second = (bag.stamp[s] for s in segs)
    t0 = int(first.min())
    on_first = (bag.cmd_stamp >= t0) & (bag.cmd_stamp <= first.max() + 1000 * DT) \
        & ((bag.cmd_stamp - t0) % DT == 0)
    first_new_pub = int(bag.pub_ns[segs[1]].min())
    # the controller's watchdog: one fail-passive notice (vector.x = 1, u = 0, never applied
    # by a plant) after its last answer to the first plant. (Not "after the kill": a plant
    # descheduled for > 10 ms just before the kill already earned that notice, and the
    # controller then has no new state to answer, so it sends no second one.)
    answers = on_first & ~bag.cmd_notice & (bag.cmd_pub < first_new_pub)
    assert answers.any(), "the controller answered no state of the first plant"
    last_answer_pub = int(bag.cmd_pub[answers].max())
    notices = np.flatnonzero(on_first & bag.cmd_notice & (bag.cmd_pub > last_answer_pub)
                             & (bag.cmd_pub < first_new_pub))
    assert notices.size == 1, ("expected one fail-passive notice after the last answer "
                               f"to the dead plant, got {notices.size}")
    i = int(notices[0])
    assert bag.cmd_u[i] == 0.0
    # ... stamped with the last state it answered ...
    assert bag.cmd_stamp[i] == bag.cmd_stamp[answers].max()
    # ... and never before the state timeout: it is sent 10 ms (state_timeout_s) after that
    # answer at the earliest, and the answer after the state was published
    rec0 = bag.record(0)
    row = rec0._row.get(int(_k(bag.cmd_stamp[i], t0)))
    if row is not None:
        assert bag.cmd_pub[i] - rec0.state_pub[row] >= 10 * DT
    # nothing else until the new plant's first state
    between = (bag.cmd_pub > bag.cmd_pub[i]) & (bag.cmd_pub < first_new_pub)
    assert not between.any(), bag.cmd_stamp[between][:5]
    detect_ms = (bag.cmd_pub[i] - int(bag.pub_ns[segs[0]][np.argmax(first)])) / 1e6
    ph.data["state_detect_ms"] = detect_ms
    print(f"\nsimulator SIGKILL: controller output u = 0 {detect_ms:.1f} ms after the last "
          f"recorded state ({st['message']})")
    # the new plant applies the controller's commands: the fixture waited until it had
    # counted RESUMED_STEPS steps that applied a command, before the controller was
    # stopped; each of them is the law's output for the state it answered
    rec = bag.record(1)
    early = rec.steps_of(0, ph.t["ctl_stop"])
    applied = early & np.isin(rec.why, APPLYING)
    assert int(applied.sum()) + rec.holes(early) >= RESUMED_STEPS, int(applied.sum())
    checked, _lost, bad = _law_check(rec, early)
    assert checked >= 1 and not bad, bad[:5]


def test_corrupted_imu_samples_are_dropped_and_counted(graph_run):
    g, ph, bag = graph_run
    ph.require("imu")
    b, small, after = ph.data["mon_before"], ph.data["mon_small"], ph.data["mon_after"]
    sent = ph.data["imu"]["sent"]
    # the small blocks: every sample reached the monitor (reliable) and was counted once
    assert _delta(b, small, "dropped_nonfinite") == sent["nan"] + sent["inf"]
    assert _delta(b, small, "dropped_frame") == sent["frame"]
    assert _delta(b, small, "dropped_future") == sent["future"]
    assert _delta(b, small, "dropped_backwards") == sent["backwards"]
    # the burst: what reached the monitor (its reader keeps the newest 2000) was counted,
    # never more than was sent
    got = {k: _delta(small, after, f"dropped_{k}") for k in
           ("nonfinite", "frame", "backwards", "future")}
    want = {"nonfinite": sent["burst_nan"], "frame": sent["burst_frame"],
            "backwards": sent["burst_backwards"], "future": sent["burst_future"]}
    print(f"\nIMU burst of 10000: dropped and counted {got} of {want}")
    for k in got:
        assert 1 <= got[k] <= want[k], (k, got, want)
    # the monitor survived and keeps weighting the real samples
    assert _delta(small, after, "samples") > 0
    assert ph.data["alive_end"]["monitor"] and ph.data["rc"]["monitor"] == 0


def test_corrupted_states_are_never_answered_into_the_plant(graph_run):
    g, ph, bag = graph_run
    ph.require("state")
    b, a = ph.data["ctl_before"], ph.data["ctl_after"]
    log = ph.data["state"]
    # the controller took every kind the injector confirmed (see STATE_UNTIL): non-finite
    # ones answered with u = 0, malformed and wrong-frame ones dropped; each counted, never
    # more often than sent
    assert log["confirmed"] == {k: True for k in STATE_UNTIL}, log["confirmed"]
    sent = log["sent"]
    n_nonfinite = sum(sent.get(k, 0) for k in ("nan", "inf", "burst_nan", "burst_inf"))
    assert 1 <= _delta(b, a, "state_nonfinite") <= n_nonfinite
    assert 1 <= _delta(b, a, "state_malformed") <= sent["malformed"] + sent["burst_malformed"]
    assert 1 <= _delta(b, a, "state_frame") <= sent["frame"] + sent["burst_frame"]
    assert bag.n_injected_states >= 1                # the recorder saw them too
    # every step the first plant applied a command, the command was the law's output for one
    # of the plant's own states (k - age): an answer to an injected state never reached the
    # actuator. Checked over the whole run, the injection included.
    rec = bag.record(0)
    checked, lost, bad = _law_check(rec, np.ones(rec.k.size, dtype=bool))
    assert not bad, f"{len(bad)} of {checked} steps applied another command: {bad[:5]}"
    window = rec.steps_of(ph.t["state_start"], ph.t["state_end"])
    in_window, _l, _b = _law_check(rec, window)
    # (the plant applies a command whenever one arrives within its command timeout; over
    # the seconds of the injection that happened, or the graph was not controlling at all.
    # Counted from the record itself: whether the recorder kept the states those commands
    # answered, so that the law can be checked on them, depends on it keeping up)
    applied_in_window = int(np.isin(rec.why[window], APPLYING).sum())
    assert applied_in_window >= 1, "the plant applied no command during the injection"
    print(f"\ncorrupted states: {checked} applied commands checked ({in_window} during the "
          f"injection, of {applied_in_window} applied then), {lost} whose state the "
          "recorder lost")


def test_corrupted_commands_are_clamped_or_dropped_and_counted(graph_run):
    g, ph, bag = graph_run
    ph.require("cmd")
    log = ph.data["cmd"]
    assert log["confirmed"] == {k: True for k in CMD_UNTIL_APPLIED}, log["confirmed"]
    b, a = ph.data["sim_before"], ph.data["sim_after"]
    rec = bag.record(1)
    # the injector's answers to their own states: what the plant must apply for them (the
    # clamp to [-1, 1]), or None for a kind it must refuse
    kind_of: dict[int, str] = {}
    expected: dict[int, object] = {}
    for s, kind, u, _r in log["commands"]:
        if kind in OWN_STAMP:
            kind_of[s] = kind
            expected[s] = max(-1.0, min(1.0, u)) if kind in ("valid", "pos5", "neg5") \
                else None
    first_injected = min(kind_of)
    checked, lost, bad = _law_check(rec, np.ones(rec.k.size, dtype=bool), expected)
    # every step applied either an injector's valid (clamped) answer, or before the
    # injection the controller's (the law's output): never a NaN/Inf, wrong-frame, future,
    # backwards or burst command
    assert not bad, f"{len(bad)} of {checked} steps: {bad[:5]}"
    applying = np.isin(rec.why, APPLYING)
    js = rec.t0 + rec.j * DT
    ctl = applying & ~np.isin(js, list(kind_of))
    assert np.all(js[ctl] < first_injected)
    applied = {kind: rec.u[applying & np.isin(js, [s for s, k in kind_of.items()
                                                    if k == kind])]
               for kind in set(kind_of.values())}
    # +-5 reach the actuator as exactly +-1, the valid command as itself (the injector went
    # on until the plant had applied one of each: CMD_UNTIL_APPLIED)
    assert applied["pos5"].size and np.all(applied["pos5"] == 1.0)
    assert applied["neg5"].size and np.all(applied["neg5"] == -1.0)
    assert applied["valid"].size and np.all(applied["valid"] == CMD_VALUES["valid"])
    for kind in ("nan", "inf", "ninf", "frame"):
        assert applied.get(kind, np.zeros(0)).size == 0, kind
    assert np.all(np.isfinite(rec.u))
    for v in (CMD_VALUES["frame"], CMD_VALUES["future"], CMD_VALUES["backwards"], CMD_BURST_U):
        assert not np.any(rec.u == v), v
    # the plant counted each kind of bad command. At least one of each block reached its
    # rule: its command input is best effort depth 1, and the last command of a block stays
    # there until the plant takes it (the next block starts 0.3 s later). The clamp counts
    # at least the +-5 commands it applied.
    sent = log["sent"]
    got = {key: _delta(b, a, key) for key in
           ("cmd_clamped", "cmd_nan", "cmd_frame", "cmd_foreign", "cmd_late")}
    print(f"\ncommands sent {sent}; plant counted {got}; {checked} applied steps checked "
          f"({lost} whose state the recorder lost)")
    # (the clamp's lower bound holds by design: the injector went on until the plant had
    # applied a +5 and a -5. Whether a given bad kind reached the plant's rules at all
    # depends on the plant taking one of its block's commands before the next block replaced
    # it -- best effort, depth 1 -- so per kind only the upper bound is asserted; seen: a
    # run where the plant took none of them, 0 of each counted)
    assert 2 <= got["cmd_clamped"] <= sent["pos5"] + sent["neg5"]
    assert 0 <= got["cmd_nan"] <= sent["nan"] + sent["inf"] + sent["ninf"]
    assert 0 <= got["cmd_frame"] <= sent["frame"]
    assert 0 <= got["cmd_late"] <= sent["backwards"]
    assert 0 <= got["cmd_foreign"] <= sent["future"] + sent["burst"]


def test_actuator_never_sees_a_command_outside_its_range(graph_run):
    g, ph, bag = graph_run
    for seg in range(len(bag.segments())):
        rec = bag.record(seg)
        assert np.abs(rec.x[:, 6]).max() < KA
        assert np.all(np.abs(rec.u) <= 1.0)
    print(f"\nmax |Fa| over the whole run {np.abs(bag.x[:, 6]).max():.0f} N (ka = {KA:g} N); "
          f"max |u| applied {np.abs(bag.ap_u).max():.3f}")


def test_nodes_survive_the_injection_and_stop_cleanly(graph_run):
    g, ph, bag = graph_run
    ph.require("imu", "state", "cmd")
    assert all(ph.data["alive_end"].values()), ph.data["alive_end"]
    assert ph.data["rc"] == {"sim": 0, "controller": 0, "road": 0, "monitor": 0}, ph.data["rc"]
    assert ph.data["ctl_rc"] == 0


# ============================================================================ launcher_run
SKYHOOK_C = 20000.0       # N s/m, ten times the default: drives the seat to its end stops


@pytest.fixture(scope="module")
def launcher_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("launcher")
    run_dir = tmp / "run"
    pf = tmp / "aggressive.yaml"
    pf.write_text(f"lqr_controller:\n  ros__parameters:\n    skyhook_c: {SKYHOOK_C}\n")
    listen_dir = tmp / "listen"
    listen_dir.mkdir()
    from inject import DiagLog
    from seatstack.launch.processes import graph_env
    env = graph_env()
    listener = subprocess.Popen([sys.executable, INJECT, "listen", "--out",
                                 str(listen_dir / "diag.jsonl"), "--stroke", "0.041"], env=env,
                                start_new_session=True, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    nice = ["nice", "-n", str(Graph.NICE)] if os.geteuid() == 0 else []
    # lockstep (simulated time): the plant steps once the controller has answered, so the
    # drive is the offline engine's whatever the machine's load, and reaches the end stops
    # as that one does (in real time a loaded host leaves the plant passive for stretches)
    launcher = subprocess.Popen([*nice, *SEATSTACK, "run", "--quiet", "--no-offline", "--bag",
                                 str(run_dir), "--road", "D", "--speed", "80", "--controller",
                                 "skyhook", "--params", str(pf), "--duration", "120",
                                 "--lockstep", "--no-rt"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ), start_new_session=True)
    out = {"run_dir": run_dir}
    try:
        diag = DiagLog(listen_dir / "diag.jsonl")
        # SIGINT once the seat has been near its end stops (in the offline engine, whose
        # drive lockstep reproduces, 100 such states by 7.1 s of the 120 s drive), or, if it
        # never gets there, while the drive is surely still running (lockstep on a loaded
        # machine runs far slower than real time)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and launcher.poll() is None:
            # drive until the seat has been near its end stops for a while (>= 0.1 s)
            s = diag.last("stroke")
            if s and int(s["values"]["beyond"]) >= 100:
                break
            time.sleep(0.2)
        out["children"] = _children(run_dir)
        out["beyond"] = int(s["values"]["beyond"]) if s else 0
        out["t_sigint"] = time.monotonic()
        out["launcher_signals"] = _signal_state(launcher.pid)   # for a failure's message
        launcher.send_signal(signal.SIGINT)
        gone = {}
        while time.monotonic() - out["t_sigint"] < 30:
            alive = {pid for pid, _ in _children(run_dir)}
            for pid, args in out["children"]:
                if pid not in alive and pid not in gone:
                    gone[pid] = time.monotonic() - out["t_sigint"]
            if not alive and launcher.poll() is not None:
                break
            time.sleep(0.01)
        out["launcher_gone_s"] = time.monotonic() - out["t_sigint"]
        out["gone"] = gone
        try:
            out["stdout"], out["stderr"] = launcher.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                "the launcher did not exit within 60 s of its SIGINT; its signal state "
                f"before the SIGINT: {out['launcher_signals']}; now: "
                f"{_signal_state(launcher.pid)}; where it is: {_stack_of(launcher.pid)}; "
                f"nodes gone: {len(gone)} of {len(out['children']) - 1}") from None
        out["rc"] = launcher.returncode
        out["left"] = _children(run_dir)
    finally:
        for p in (launcher, listener):
            try:
                os.killpg(p.pid, signal.SIGINT if p is listener else signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(10)
        for pid, _ in _children(run_dir):
            os.kill(pid, signal.SIGKILL)
    return out


def _signal_state(pid: int) -> dict[str, str]:
    """The kernel's SigBlk / SigIgn / SigCgt masks and state of ``pid`` (a hung process's
    clue: a SIGINT that is blocked or ignored never reaches Python's handler)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError as exc:
        return {"error": str(exc)}
    return {k: v.strip() for k, v in (ln.split(":", 1) for ln in text.splitlines() if ":" in ln)
            if k in ("State", "SigBlk", "SigIgn", "SigCgt")}


def _stack_of(pid: int) -> str:
    """``py-spy dump`` of ``pid`` if py-spy is installed, else the kernel's wait channel."""
    spy = Path(sys.executable).with_name("py-spy")
    if spy.exists():
        r = subprocess.run([str(spy), "dump", "-p", str(pid)], capture_output=True, text=True,
                           timeout=30)
        return r.stdout[-3000:] or r.stderr[-500:]
    try:
        return "wchan " + Path(f"/proc/{pid}/wchan").read_text()
    except OSError as exc:
        return str(exc)


def _children(marker: Path) -> list[tuple[int, str]]:
    """Processes whose command line mentions ``marker`` (read from /proc: ps truncates
    command lines to $COLUMNS when that is set)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            args = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if str(marker) in args:
            out.append((int(entry.name), args.strip()))
    return out


def test_sigint_to_the_launcher_stops_every_process_and_closes_the_bags(launcher_run):
    r = launcher_run
    assert len(r["children"]) >= 6, r["children"]           # launcher + 5 nodes
    assert r["rc"] == 130 and "Traceback" not in r["stderr"], r["stderr"]
    assert r["left"] == [], r["left"]
    slowest = max(r["gone"].values())
    print(f"\nSIGINT: every node stopped within {slowest:.2f} s, the launcher within "
          f"{r['launcher_gone_s']:.2f} s")
    # the launcher SIGINTs every node, waits 5 s and SIGKILLs what is left (seatstack run):
    # how fast a node stops is a figure; that none is left behind is the design. Whether
    # each stopped on its own shows in its bag (below: closed, not recovered)
    assert len(r["gone"]) == len(r["children"]), r["gone"]
    # complete bags: metadata.yaml written at close, readable without recovery by our
    # reader and by rosbags
    from rosbags.highlevel import AnyReader
    from seat_common.bag.reader import BagReader
    for name in ("graph", "comfort"):
        bag_dir = r["run_dir"] / name
        assert (bag_dir / "metadata.yaml").exists(), name
        assert BagReader(bag_dir).message_count > 0
        with AnyReader([bag_dir]) as reader:
            assert reader.message_count > 0
    meta = (r["run_dir"] / "graph" / "metadata.yaml").read_text()
    assert "message_count" in meta


def test_stroke_guard_caps_an_aggressive_gain_near_the_end_stops(launcher_run):
    """What reached the actuator (the plant's record) near the end stops: never beyond the
    taper cap of the state it answered, and the guard really limited the sky-hook there."""
    from seat_analysis.extract import load_run
    run = load_run(launcher_run["run_dir"])
    # the listener saw the seat beyond 0.041 m on >= 100 states before the SIGINT; in
    # lockstep the plant applied an answer to every one of them before stepping on
    assert launcher_run["beyond"] >= 100, launcher_run["beyond"]
    limit, taper = 0.05, 0.8
    s_on, span = taper * limit, (1 - taper) * limit
    applying = np.isin(run.applied_why, APPLYING)
    t0 = int(run.state_stamp_ns[0])
    ks = (run.state_stamp_ns - t0) // DT
    j = (run.applied_stamp_ns[applying] - t0) // DT - run.applied_age[applying]
    row = np.searchsorted(ks, j)
    ok = row < ks.size
    ok[ok] &= ks[row[ok]] == j[ok]
    xs, u = run.x[row[ok]], run.applied_u[applying][ok]
    stroke = xs[:, 0] - xs[:, 2]
    cap = np.clip((limit - np.abs(stroke)) / span, 0.0, None)
    up, down = stroke > s_on, stroke < -s_on
    near = int(up.sum() + down.sum())
    assert near >= 100, f"the plant applied {near} commands near the end stops"
    assert np.all(u[up] <= cap[up] + TOL), "pushed toward the upper stop beyond the cap"
    assert np.all(u[down] >= -cap[down] - TOL), "pushed toward the lower stop beyond the cap"
    # the guard was active: the raw sky-hook command would have exceeded the cap there
    raw = np.clip(-(SKYHOOK_C / KA) * xs[:, 1], -1.0, 1.0)
    limited = int((raw[up] > cap[up] + 1e-6).sum() + (raw[down] < -cap[down] - 1e-6).sum())
    print(f"\nstroke guard: {near} applied commands beyond 0.8 x stroke limit, "
          f"{limited} of them limited; max |z1 - z2| {np.abs(stroke).max() * 1e3:.1f} mm")
    assert limited >= 5

"""A long graph run with periodic injected faults, measured from the bag and /proc.

The graph is the one ``seatstack run`` starts (same params, same launcher, localhost-only
discovery). Every ``fault_period_s`` the controller is SIGKILLed and, ``restart_delay_s``
later, a new controller is started; a restarted controller is killed only once it has been
up (its node constructed) for ``fault_period_s``, however long its start-up took. At the end of the drive the producers stop first and
the recorder last, as in ``seatstack run``. The report (:func:`run_soak`) holds:

* ``rss``: resident memory of every process instance, sampled every second (psutil), and
  its growth after the warm-up (first sample after ``warmup_s`` of its life -> last);
* ``loss``: per topic, messages published (the publishers' own counters on /diagnostics)
  against messages recorded in the bag; for the commands, per controller instance, also the
  commands the plant applied that the recorder's copy lacks (only a killed controller's
  last ones can be);
* ``record``: the plant's own record of every step (``/seat/applied``: the command applied,
  why, its age): steps per reason, steps that break the plant's command rule (none by
  design), and the physics re-simulated from it (exact);
* ``trips``: every switch of the plant to u = 0 (fail-passive), from that record: the first
  passive step, the command it had held and that command's age there, the watchdog's
  reaction in steps (the command timeout by the rule, 10 steps = 10 ms) and how long u = 0
  lasted; ``faults`` lists the injected ones with the trip each caused. The recorder's copy
  of the commands is not used for this: it can lack a SIGKILLed controller's last commands
  (a fact of DDS), the plant's record cannot;
* ``integrity``: the final bag opened and fully read by ``rosbags`` (AnyReader) and by
  Foxglove's ``mcap`` reader (CRCs checked).
"""
from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from seatstack.errors import LaunchError
from seatstack.soak.bagcheck import bag_integrity, passive_trips, rule_violations

__all__ = ["SoakOptions", "run_soak", "format_report"]

_SAMPLE_PERIOD_S = 1.0
_CONTROLLER = "lqr_controller"
#: /seat/applied reasons of a step that applied a command (seat_common.interfaces: fresh,
#: held, refused-and-held)
_APPLYING = (0, 1, 3)


@dataclass
class SoakOptions:
    """Options of ``seatstack soak`` (SI units as named)."""

    duration_s: float = 600.0
    fault_period_s: float = 60.0
    restart_delay_s: float = 1.0
    warmup_s: float = 30.0
    road: str = "B"
    speed_kmh: float = 100.0
    seed: int = 0
    bag: str | None = None
    domain_id: int | None = None
    params: str | None = None
    rt: bool = True                 # the real-time profile where permitted (--no-rt: off)

    def validate(self) -> None:
        def positive(name: str, v: float, zero_ok: bool = False) -> None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0 or (v == 0 and not zero_ok):
                raise LaunchError(f"{name} must be a finite number {'>=' if zero_ok else '>'} "
                                  f"0 s, got {v!r}")
        positive("--duration", self.duration_s)
        positive("--fault-period", self.fault_period_s)
        positive("--restart-delay", self.restart_delay_s, zero_ok=True)
        positive("--warmup", self.warmup_s, zero_ok=True)
        if self.warmup_s >= self.duration_s:
            raise LaunchError(f"--warmup ({self.warmup_s:g} s) must be shorter than "
                              f"--duration ({self.duration_s:g} s)")
        if self.restart_delay_s >= self.fault_period_s:
            raise LaunchError(f"--restart-delay ({self.restart_delay_s:g} s) must be shorter "
                              f"than --fault-period ({self.fault_period_s:g} s)")
        if self.domain_id is not None and not 0 <= self.domain_id <= 232:
            raise LaunchError(f"--domain-id must be 0..232, got {self.domain_id}")


@dataclass
class _Instance:
    name: str
    pid: int
    started_ns: int
    ended_ns: int = 0
    killed: bool = False
    samples: list = field(default_factory=list)   # (t_ns, rss_bytes)


def run_soak(opt: SoakOptions, progress=None, status: bool = False) -> dict:
    """Run the soak and return the report (see the module docstring). ``progress(done,
    total)`` is called every sample period; ``status``: the live status display
    (seatstack.live.monitor) on stderr."""
    import psutil

    from seatstack.commands.run import prepare_run_dir
    from seatstack.launch.graph import RunOptions, build_params, graph_nodes, write_params
    from seatstack.launch.processes import ProcessLauncher, graph_env

    opt.validate()
    ropt = RunOptions(road=opt.road, speed_kmh=opt.speed_kmh, controller="lqr",
                      duration_s=opt.duration_s, seed=opt.seed, params=opt.params, rt=opt.rt)
    params = build_params(ropt)              # every input checked before anything starts
    if opt.bag is None:
        import datetime as _dt
        opt.bag = str(Path("bags") / f"{_dt.datetime.now():%Y%m%d_%H%M%S}_soak")
    run_dir = prepare_run_dir(opt.bag, ropt)
    params["recorder"]["ros__parameters"]["bag_dir"] = str(run_dir / "graph")
    params["comfort_monitor"]["ros__parameters"]["bag_dir"] = str(run_dir / "comfort")
    params_file = write_params(params, run_dir / "params.yaml")
    launcher = ProcessLauncher(params_file, run_dir / "logs", "", graph_env(False, opt.domain_id))
    instances: list[_Instance] = []
    faults: list[dict] = []
    modules = {n.name: n.module for n in graph_nodes("sim")}

    def start(name: str, log_name: str | None = None) -> None:
        p = launcher.start(log_name or name, modules[name])
        instances.append(_Instance(log_name or name, p.popen.pid, time.time_ns()))

    t_launch = time.monotonic()
    t_start = None                  # when the plant started stepping: the drive's clock
    sim_log = run_dir / "logs" / "seat_sim.log"
    interrupted = False
    live = None
    try:
        for name in modules:
            start(name)
        if status:
            from seatstack.live.monitor import LiveStatus
            live = LiveStatus(launcher.env, opt.duration_s, opt.speed_kmh).__enter__()
        sim = launcher.get("seat_sim")
        limit_s = opt.duration_s + 120.0
        next_fault = opt.fault_period_s
        ready: dict[str, float] = {}    # controller -> drive time its node was constructed
        next_sample = 0.0
        n_ctl = 0
        while sim.alive:
            if t_start is None and _stepping(sim_log):
                t_start = time.monotonic()
            # faults are timed in drive time: a slow start-up (seconds of imports on a
            # loaded machine) must not put the first kill before the controller commands
            el = 0.0 if t_start is None else time.monotonic() - t_start
            if time.monotonic() - t_launch > limit_s:
                raise LaunchError(f"the soak did not finish within {limit_s:.0f} s; see "
                                  f"{run_dir / 'logs'}")
            bad = [p for p in launcher.failed() if not p.name.startswith(_CONTROLLER)]
            if bad:
                raise LaunchError(f"node {bad[0].name} exited with code "
                                  f"{bad[0].popen.returncode}: {bad[0].last_error()}")
            if el >= next_sample:
                next_sample += _SAMPLE_PERIOD_S
                _sample(psutil, instances)
                if progress:
                    progress(min(el, opt.duration_s), opt.duration_s)
            current = [p for p in launcher.procs if p.name.startswith(_CONTROLLER)
                       and p.alive]
            current = current[-1] if current else None
            if current is not None and current.name not in ready and _constructed(current):
                ready[current.name] = el
            # a fault every fault_period_s of drive time, and never before the controller
            # then running has been up (its node constructed) for fault_period_s: a restarted
            # controller's start-up (seconds of imports on a loaded machine) must not let the
            # next kill hit a controller that never ran
            if t_start is not None and current is not None and current.name in ready \
                    and next_fault <= el < opt.duration_s - opt.restart_delay_s - 2.0 \
                    and el - ready[current.name] >= (opt.fault_period_s if faults else 0.0):
                next_fault = el + opt.fault_period_s
                t_kill = time.time_ns()
                os.killpg(current.popen.pid, signal.SIGKILL)
                current.popen.wait(10)
                for inst in instances:
                    if inst.pid == current.popen.pid:
                        inst.ended_ns, inst.killed = t_kill, True
                time.sleep(opt.restart_delay_s)
                n_ctl += 1
                t_restart = time.time_ns()
                start(_CONTROLLER, f"{_CONTROLLER}_{n_ctl}")
                faults.append({"kind": "controller SIGKILL + restart", "t_kill_ns": t_kill,
                               "t_restart_ns": t_restart,
                               "at_s": round((t_kill - instances[0].started_ns) / 1e9, 1)})
            time.sleep(0.05)
        _sample(psutil, instances)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        second_ctrl_c = None
        if live is not None:
            try:
                live.__exit__()
            except KeyboardInterrupt as exc:  # Ctrl-C meanwhile: stop the graph all the same
                interrupted, second_ctrl_c = True, exc
        if interrupted:
            launcher.stop(timeout_s=5.0)
        else:
            from seatstack.commands.run import RECORDER_STOP_S
            names = [p.name for p in launcher.procs]
            # the last controller outlives the plant by >= 1 diagnostics period, so its
            # final command count is on /diagnostics (and in the bag)
            time.sleep(1.3)
            # as seatstack run: the producers first (each waits until the recorder has
            # acknowledged what it sent), the recorder last, with time to write what it still
            # holds (on a loaded machine it may be seconds behind; a SIGKILL after a fixed
            # 2 s would lose what it had not written)
            launcher.stop([n for n in names if n not in ("recorder", "comfort_monitor")],
                          timeout_s=10.0)
            time.sleep(0.3)
            launcher.stop(["comfort_monitor"], timeout_s=10.0)
            time.sleep(0.3)
            launcher.stop(timeout_s=RECORDER_STOP_S)
        now = time.time_ns()
        for inst in instances:
            inst.ended_ns = inst.ended_ns or now
        if second_ctrl_c is not None:
            raise second_ctrl_c
    rcs = {p.name: p.popen.returncode for p in launcher.procs}
    report = {"options": asdict(opt), "run_dir": str(run_dir),
              "wall_s": round(time.monotonic() - t_start, 1), "returncodes": rcs,
              "faults": faults}
    report["rss"] = _rss_report(instances, opt.warmup_s)
    report.update(_bag_report(run_dir, instances, faults))
    report["integrity"] = {"graph": bag_integrity(run_dir / "graph"),
                           "comfort": bag_integrity(run_dir / "comfort")}
    rec = report["record"]
    report["ok"] = bool(report["integrity"]["graph"]["ok"]
                        and report["integrity"]["comfort"]["ok"]
                        and rec.get("rule_violations") == 0
                        and (rec.get("resim_max_rel_error") is None
                             or rec["resim_max_rel_error"] <= 1e-9)
                        and all(f.get("trip_steps") == rec["timeout_steps"] for f in faults)
                        and all(i["applied_not_recorded"] == 0 or
                                (i["killed"] and i["not_recorded_only_at_the_end"])
                                for i in report["loss"]["/seat/actuator_cmd"]["per_instance"]))
    return report


def _sample(psutil, instances: list[_Instance]) -> None:
    t = time.time_ns()
    for inst in instances:
        if inst.ended_ns:
            continue
        try:
            proc = psutil.Process(inst.pid)
            if proc.status() == psutil.STATUS_ZOMBIE:
                continue
            rss = proc.memory_info().rss
        except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
            continue
        if rss > 0:
            inst.samples.append((t, rss))


def _constructed(proc) -> bool:
    """Whether a controller has logged that its node is constructed (its law designed, its
    publisher and subscriptions created)."""
    try:
        return "controller " in proc.log_path.read_text(errors="replace")
    except OSError:
        return False


def _stepping(sim_log: Path) -> bool:
    """Whether the simulator has logged that it steps (its graph is complete)."""
    try:
        return "graph complete: stepping" in sim_log.read_text(errors="replace")
    except OSError:
        return False


def _rss_report(instances: list[_Instance], warmup_s: float) -> dict:
    out = {}
    for inst in instances:
        s = [(t, r) for t, r in inst.samples if t - inst.started_ns >= warmup_s * 1e9]
        entry: dict = {"pid": inst.pid, "killed": inst.killed,
                       "life_s": round((inst.ended_ns - inst.started_ns) / 1e9, 1),
                       "samples": len(inst.samples)}
        if inst.samples:
            entry["rss_peak_mb"] = round(max(r for _t, r in inst.samples) / 2**20, 1)
        if len(s) >= 2:
            span_min = (s[-1][0] - s[0][0]) / 60e9
            growth = (s[-1][1] - s[0][1]) / 2**20
            entry.update(rss_after_warmup_mb=round(s[0][1] / 2**20, 1),
                         rss_end_mb=round(s[-1][1] / 2**20, 1),
                         growth_mb=round(growth, 2),
                         growth_mb_per_min=round(growth / span_min, 3) if span_min > 0
                         else None)
        else:
            entry["note"] = f"shorter than the warm-up ({warmup_s:g} s): no growth figure"
        out[inst.name] = entry
    return out


def _counter(status: dict, key: str) -> int | None:
    v = status["values"].get(key)
    try:
        return int(v)
    except (TypeError, ValueError):
        return None


def _plant_timing(run_dir: Path) -> tuple[int, int]:
    """(step [ns], command timeout [steps]) of the run's simulator (its params.yaml)."""
    import yaml
    from seat_common.interfaces import COMMAND_TIMEOUT_S
    p = run_dir / "params.yaml"
    sim = (yaml.safe_load(p.read_text()) or {}).get("seat_sim", {}).get(
        "ros__parameters", {}) if p.exists() else {}
    dt_s = 1.0 / float(sim.get("rate_hz", 1000.0))
    timeout_s = float(sim.get("command_timeout_s", COMMAND_TIMEOUT_S))
    return int(round(dt_s * 1e9)), max(1, int(round(timeout_s / dt_s)))


def _plant_command_age_ms(run, t_from_ns: int, t_to_ns: int) -> float | None:
    """The command age the plant reported in its first fail-passive ERROR recorded in
    [t_from_ns, t_to_ns] (log time) [ms]."""
    for t, st in run.diagnostics:
        if (st["name"].endswith("seat_sim") and "command_age_ms" in st["values"]
                and t_from_ns <= t <= t_to_ns):
            try:
                return float(st["values"]["command_age_ms"])
            except (TypeError, ValueError):
                return None
    return None


def _bag_report(run_dir: Path, instances: list[_Instance], faults: list[dict]) -> dict:
    from seat_analysis.extract import load_run
    from seat_common.bag import bag_info
    run = load_run(run_dir)
    counts = bag_info(run_dir / "graph").topic_counts
    loss: dict[str, dict] = {}
    sim = run.last_diagnostic("seat_sim")
    published = _counter(sim, "published") if sim else None
    for topic in ("/seat/state", "/seat/imu", "/bus/tyre_force", "/bus/floor_imu"):
        if topic in counts or topic == "/seat/state":
            rec = counts.get(topic, 0)
            loss[topic] = {"published": published, "recorded": rec,
                           "lost": None if published is None else published - rec,
                           "source": "seat_sim's published counter (final /diagnostics)"}
    # the plant's record: one message per step, so its "steps" counter is what it published
    steps = _counter(sim, "steps") if sim else None
    loss["/seat/applied"] = {"published": steps, "recorded": counts.get("/seat/applied", 0),
                             "lost": None if steps is None else
                             steps - counts.get("/seat/applied", 0),
                             "source": "seat_sim's steps counter (final /diagnostics)"}
    dt_ns, timeout_steps = _plant_timing(run_dir)
    t0 = int(run.state_stamp_ns[0]) if run.state_stamp_ns.size else (
        int(run.applied_stamp_ns[0]) if run.applied_stamp_ns.size else 0)
    # the commands the plant applied (fresh or held), by the stamp of the state they answer
    applying = np.isin(run.applied_why, _APPLYING) & (run.applied_age >= 0)
    applied_stamps = np.unique(run.applied_stamp_ns[applying]
                               - run.applied_age[applying] * dt_ns)
    answers = ~run.cmd_notice if run.cmd_notice.size == run.cmd_stamp_ns.size else \
        np.ones(run.cmd_stamp_ns.size, dtype=bool)
    copy_stamp, copy_pub = run.cmd_stamp_ns[answers], run.cmd_publish_ns[answers]
    # which controller answered: the one alive when the state was published (a stamp is the
    # step's deadline, and an overrunning plant publishes late); the stamp itself for a
    # state the recorder lost
    st_stamp, st_pub = run.state_stamp_ns, run.state_publish_ns
    if st_stamp.size:
        i = np.minimum(np.searchsorted(st_stamp, applied_stamps), st_stamp.size - 1)
        applied_pub = np.where(st_stamp[i] == applied_stamps, st_pub[i], applied_stamps)
    else:
        applied_pub = applied_stamps
    # commands, per controller instance: its last reported count against the commands it
    # had published by then (publish times are the controller's own clock, as the status's;
    # the counter is read just before the status is sent: 'lost' can be a few below 0), and
    # the commands the plant applied from it (answers to states stamped during its life)
    # that the recorder's copy lacks: a SIGKILLed controller's last ones only
    ctl = [(t, st) for t, st in run.diagnostics if st["name"].endswith(_CONTROLLER)
           and "commands" in st["values"]]
    pub_ns = run.cmd_publish_ns
    cmd_pub, cmd_rec = 0, 0
    per = []
    insts = [i for i in instances if i.name.startswith(_CONTROLLER)]
    diag_pub = _diag_publish_times(run_dir)
    for inst in insts:
        life = (applied_pub >= inst.started_ns) & (applied_pub <= inst.ended_ns)
        mine_applied = applied_stamps[life]
        in_copy = copy_stamp[(copy_pub >= inst.started_ns) & (copy_pub <= inst.ended_ns)]
        missing = mine_applied[~np.isin(mine_applied, in_copy)]
        entry = {"instance": inst.name, "killed": inst.killed,
                 "applied_commands": int(mine_applied.size),
                 "applied_not_recorded": int(missing.size),
                 "not_recorded_only_at_the_end": bool(
                     missing.size == 0 or in_copy.size == 0 or missing.min() > in_copy.max())}
        mine = [(t, st) for t, st in ctl if inst.started_ns <= t <= inst.ended_ns + 5e7]
        if mine:
            t_log, st = mine[-1]
            t_pub = diag_pub.get((t_log, st["message"]), t_log)
            # every answer is counted in "commands"; the stale-state watchdog's notice (one
            # per stale event) is not
            n_pub = (_counter(st, "commands") or 0) + (_counter(st, "stale_events") or 0)
            n_rec = int(((pub_ns >= inst.started_ns) & (pub_ns <= t_pub)).sum())
            cmd_pub += n_pub
            cmd_rec += n_rec
            entry.update(published=n_pub, recorded=n_rec)
        per.append(entry)
    loss["/seat/actuator_cmd"] = {"published": cmd_pub, "recorded": cmd_rec,
                                  "lost": cmd_pub - cmd_rec, "per_instance": per,
                                  "recorded_total": counts.get("/seat/actuator_cmd", 0),
                                  "source": "each controller's last commands counter on "
                                            "/diagnostics vs the commands it published "
                                            "before that status; applied_not_recorded: "
                                            "the plant's record vs the recorder's copy"}
    road = run.last_diagnostic("road_profile")
    if road and "/road/profile" in counts:
        n = _counter(road, "samples_published")
        loss["/road/profile"] = {"published_samples": n, "recorded": counts["/road/profile"],
                                 "source": "road_profile samples_published / chunk size"}
    # the plant's record: its rule, the physics replayed from it, and every watchdog trip
    from seat_analysis.pipeline import applied_summary
    record = applied_summary(run, run_dir) or {}
    bad = rule_violations(run.applied_why, run.applied_age, run.applied_u, timeout_steps)
    record.update(timeout_steps=timeout_steps, rule_violations=int(bad.size),
                  rule_violations_first=[
                      {"stamp_ns": int(run.applied_stamp_ns[i]), "why": int(run.applied_why[i]),
                       "age": int(run.applied_age[i]), "u": float(run.applied_u[i])}
                      for i in bad[:5]])
    trips = passive_trips(run.applied_stamp_ns, run.applied_why, run.applied_age,
                          run.applied_u, dt_ns, t0_ns=t0)
    # when the plant decided step k: it publishes state k + 1 right after choosing the
    # command of step k (the stamps are the steps' deadlines; an overrunning plant decides
    # late, so the faults, timed by the wall clock, are matched by decision time)
    ks = (run.state_stamp_ns - t0) // dt_ns

    def decided(k: int) -> int:
        i = int(np.searchsorted(ks, k + 1))
        return int(run.state_publish_ns[i]) if i < ks.size else 2**63 - 1

    for f in faults:
        # the trip the kill caused: the passive stretch the plant was in when the new
        # controller was started (the killed one had been dead for restart_delay_s, the new
        # one was not running yet): by design exactly one
        span = [t for t in trips if decided(t.k_onset) <= f["t_restart_ns"]
                < decided(t.k_onset + t.passive_steps)]
        if span:
            t = max(span, key=lambda t: t.passive_steps)
            f.update(trip_steps=t.steps if t.exact else None, trip_ms=t.reaction_ms
                     if t.exact else None, trip_stamp_ns=t.stamp_ns,
                     passive_s=t.passive_steps * dt_ns / 1e9, held_command_k=t.k_cmd,
                     onset_after_kill_ms=round((decided(t.k_onset) - f["t_kill_ns"]) / 1e6, 1),
                     # its ERROR, sent while it decided the first passive step (after
                     # publishing the state before it)
                     plant_reported_age_ms=_plant_command_age_ms(
                         run, decided(t.k_onset - 1), decided(t.k_onset) + 1_000_000_000))
            if not t.exact:
                f.update(trip_steps_min=t.steps_min, trip_steps_max=t.steps,
                         note="the recorder lost the plant's record of the switch itself")
        else:
            f.update(trip_steps=None, note="no switch to u = 0 found after the kill")
    steps_all = np.array([t.steps for t in trips if t.exact], dtype=int)
    injected = {f.get("trip_stamp_ns") for f in faults}
    return {
        "loss": loss,
        "record": record,
        "trips": {
            "count": len(trips),
            "onset_not_recorded": sum(1 for t in trips if not t.exact),
            "injected": sum(1 for t in trips if t.stamp_ns in injected),
            "reaction_steps_max": int(steps_all.max()) if steps_all.size else None,
            "reaction_steps_min": int(steps_all.min()) if steps_all.size else None,
            "reaction_steps_hist": {int(k): int(v) for k, v in
                                    zip(*np.unique(steps_all, return_counts=True))},
            "all": [t.as_dict() for t in trips],
        },
        "plant": {k: sim["values"].get(k) for k in
                  ("steps", "published", "missed_steps", "overruns", "overrun_steps",
                   "samples_skipped", "fail_passive_steps", "fail_passive_events", "cmd_conflicts",
                   "conflict_steps", "latency_p50_ms", "latency_p99_ms")} if sim else {},
    }


def _diag_publish_times(run_dir: Path) -> dict:
    """(log time, message) -> publish time of the recorded /diagnostics messages."""
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    from seat_common.bag.reader import BagReader
    out = {}
    for m in BagReader(run_dir / "graph").messages(["/diagnostics"]):
        for st in deserialize_message(m.data, DiagnosticArray).status:
            out[(m.log_time_ns, st.message)] = m.publish_time_ns
    return out


def format_report(r: dict) -> str:
    """The report as text."""
    o = r["options"]
    lines = [f"seatstack soak: {o['duration_s']:g} s, controller SIGKILL + restart every "
             f"{o['fault_period_s']:g} s ({len(r['faults'])} faults); {r['wall_s']:g} s wall; "
             f"run directory {r['run_dir']}"]
    lines.append("memory (RSS after warm-up -> end):")
    for name, e in r["rss"].items():
        if "growth_mb" in e:
            lines.append(f"  {name:<22} {e['rss_after_warmup_mb']:7.1f} -> {e['rss_end_mb']:7.1f}"
                         f" MB  ({e['growth_mb']:+.2f} MB, {e['growth_mb_per_min']:+.3f} MB/min"
                         f"{', killed' if e['killed'] else ''})")
        else:
            lines.append(f"  {name:<22} {e.get('note', '')}")
    lines.append("recorder (published -> recorded):")
    for topic, e in r["loss"].items():
        if "lost" in e:
            lines.append(f"  {topic:<22} {e['published']} -> {e['recorded']} (lost {e['lost']})")
            for i in e.get("per_instance", []):
                if i["applied_not_recorded"]:
                    lines.append(f"    {i['instance']}: {i['applied_not_recorded']} of the "
                                 f"{i['applied_commands']} commands the plant applied are "
                                 "not in the bag" + (" (its last ones, killed)" if i["killed"]
                                                     and i["not_recorded_only_at_the_end"]
                                                     else ""))
        else:
            lines.append(f"  {topic:<22} {e['published_samples']} road samples in "
                         f"{e['recorded']} chunks")
    rec = r.get("record", {})
    if rec:
        resim = rec.get("resim_max_rel_error")
        lines.append(f"plant's record: {rec.get('steps')} steps, fresh {rec.get('fresh')}, "
                     f"held {rec.get('held')}, passive {rec.get('passive')}, refused "
                     f"{rec.get('refused')}, conflict {rec.get('conflict')}; "
                     f"{rec.get('rule_violations')} against the command rule; physics "
                     "replayed from it: "
                     + (f"max relative error {resim:.1e}" if resim is not None else
                        rec.get("resim_note", "not replayed")))
    t = r["trips"]
    not_rec = t.get("onset_not_recorded")
    lines.append(f"watchdog trips: {t['count']}; reaction (age of the held command at the "
                 f"first passive step, steps): {t['reaction_steps_hist']}"
                 f"{'; ' + str(not_rec) + ' with the switch not recorded' if not_rec else ''}")
    for f in r["faults"]:
        lines.append(f"  fault at {f['at_s']:6.1f} s: u = 0 after "
                     f"{f.get('trip_steps')} steps ({f.get('trip_ms')} ms), passive "
                     f"{f.get('passive_s')} s until the new controller")
    for name, e in r["integrity"].items():
        lines.append(f"bag {name}: rosbags {'ok' if e['rosbags']['ok'] else e['rosbags']}, "
                     f"mcap {'ok' if e['mcap']['ok'] else e['mcap']}, "
                     f"{e['rosbags'].get('total', '?')} messages")
    p = r.get("plant", {})
    if p:
        lines.append("plant: " + ", ".join(f"{k}={v}" for k, v in p.items()))
    lines.append("result: " + ("ok" if r["ok"] else "FAILED"))
    return "\n".join(lines)

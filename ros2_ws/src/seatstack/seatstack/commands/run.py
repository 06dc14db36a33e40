"""``seatstack run``: start the node graph for one drive, record it, print a comfort summary.

Every node is its own process (``--compose`` puts them in one process on one executor).
The run directory holds ``params.yaml`` (what every node loaded), ``logs/``, ``graph/`` (the
recorder's bag of every graph topic) and ``comfort/`` (the monitor's own bag of its metrics).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import signal
import time
from pathlib import Path

from seat_common.bag import STORAGE_PRESETS

from seatstack.errors import LaunchError
from seatstack.launch.bringup import MANAGED, bring_up
from seatstack.launch.graph import (BRIDGE_NODE, RunOptions, build_params, emulator_args, graph_nodes,
                            write_params)
from seatstack.launch.processes import ProcessLauncher, graph_env
from seat_telemetry.nodes.recorder_params import DEFAULT_STORAGE_PRESET
from seatstack.commands._controllers import ControllerOption

__all__ = ["add_parser", "run", "prepare_run_dir", "launch_graph"]

DEFAULT_BAG_ROOT = Path("bags")
#: how long the recorder may take to write what it holds after the drive [s]
RECORDER_STOP_S = 60.0


def add_parser(p) -> None:
    p.add_argument("--road", default="B", help="road class: A-D (paper) or ISO-A..ISO-H [B]")
    p.add_argument("--road-csv", default=None, help="measured road CSV (distance m, elevation m)")
    p.add_argument("--road-event", dest="road_events", action="append", default=[],
                   metavar="SPEC", help="a discrete event on top of the road (repeatable), e.g. "
                   "hump:circular:h=0.075,l=3.7@100, hump:flat-top:h=0.075,l=6,p=2.5@150, "
                   "pothole:d=0.05,l=0.6@120, step:h=0.03@300 (m; docs/road.md)")
    p.add_argument("--speed", type=float, default=100.0, help="bus speed in km/h [100]")
    p.add_argument("--controller", default="lqr", metavar="NAME", action=ControllerOption,
                   help_text="the control law, {names} [lqr]", describe=True)
    p.add_argument("--level-corner", type=float, default=None, metavar="HZ",
                   help="corner of the controller's road-level reference: it acts on heights "
                        "relative to the road level it tracks (0: absolute heights, as the "
                        "paper; lqr-paper always; docs/controllers.md) [0.15; pid 0.135]")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--duration", type=float, default=None, help="drive time in s [20]")
    g.add_argument("--distance", type=float, default=None, help="drive distance in m")
    p.add_argument("--seed", type=int, default=0, help="road seed [0]")
    p.add_argument("--bag", default=None,
                   help="run directory (must not exist or be empty) [bags/<time>_<scenario>]")
    p.add_argument("--params", default=None, help="ROS 2 params YAML applied to the nodes")
    p.add_argument("--storage-preset", default=None, choices=tuple(STORAGE_PRESETS),
                   help="the recorder's chunk compression, rosbag2's MCAP presets "
                        f"[{DEFAULT_STORAGE_PRESET}; none: uncompressed; docs/recording.md]")
    p.add_argument("--namespace", default="", help="ROS namespace for every node")
    p.add_argument("--plant", default="sim", choices=("sim", "driver", "canopen"),
                   help="sim: the simulator node; driver: the actuator driver node with the "
                        "hardware emulator behind it; canopen: the CiA 402 CANopen driver with "
                        "the CAN hub and the emulated drive behind it (docs/hardware.md) [sim]")
    p.add_argument("--no-state", action="store_true",
                   help="--plant canopen: the emulated drive sends no plant state, as a real "
                        "seat (needs --estimator kalman)")
    p.add_argument("--estimator", default=None, choices=("none", "kalman"),
                   help="none: the controller feeds back the plant's full state (the paper); "
                        "kalman: a Kalman estimate from the accelerometers and the stroke, "
                        "what a real seat measures (docs/estimation.md) [none]")
    rt = p.add_mutually_exclusive_group()
    rt.add_argument("--rt", dest="rt", action="store_true", default=True,
                    help="the real-time profile, on by default where permitted: SCHED_FIFO "
                         "loop threads on the last CPU, FIFO middleware and executor threads, "
                         "memory locked, the nodes around the loop at nice +10 "
                         "(docs/performance.md; a params file's values win)")
    rt.add_argument("--no-rt", dest="rt", action="store_false",
                    help="normal scheduling for every node")
    p.add_argument("--lockstep", action="store_true",
                   help="simulated time: the plant publishes /clock and steps as soon as the "
                        "controller has answered, every node uses use_sim_time; the result "
                        "equals the offline engine's whatever the load (with --plant driver "
                        "the emulator runs --lockstep; docs/architecture.md)")
    p.add_argument("--compose", action="store_true",
                   help="all nodes in one process on one executor (for comparison)")
    p.add_argument("--network", action="store_true",
                   help="open discovery beyond localhost (default: localhost only); with "
                        "--live the bridge listens on every interface too")
    p.add_argument("--live", action="store_true",
                   help="serve every graph topic live to the Foxglove app over WebSocket "
                        "(read-only; 1 kHz topics at 100 Hz; docs/live.md)")
    p.add_argument("--live-port", type=int, default=None,
                   help="WebSocket port of --live (0: any free port) [8765]")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID for the graph")
    p.add_argument("--no-offline", action="store_true",
                   help="skip the offline engine's side-by-side result")
    p.add_argument("--quiet", action="store_true", help="no progress display")


def prepare_run_dir(bag: str | None, opt: RunOptions) -> Path:
    """Create the run directory; refuse one that holds data or cannot be written."""
    if bag:
        run_dir = Path(bag)
    else:
        stamp = _dt.datetime.now().strftime("%Y%m%d_%H%M%S")
        run_dir = DEFAULT_BAG_ROOT / f"{stamp}_{opt.road}_{opt.speed_kmh:g}kmh_{opt.controller}"
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise LaunchError(f"bag directory {str(run_dir)!r} already exists and is not empty; "
                          "choose a new --bag (recorded data is never overwritten)")
    try:
        (run_dir / "logs").mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise LaunchError(f"bag directory {str(run_dir)!r} is not writable: "
                          f"{exc.strerror or exc}") from None
    return run_dir


def launch_graph(opt: RunOptions, run_dir: Path, *, compose: bool = False,
                 network: bool = False, domain_id: int | None = None,
                 progress: bool = True, extra_wait_s: float = 30.0,
                 status: bool | None = None, on_live=None) -> dict:
    """Run the graph to the end of the drive. Returns {node: returncode}.

    ``progress``: print the lifecycle transitions; ``status`` (default: as ``progress``):
    the live status display from the graph's /diagnostics on stderr
    (:class:`seatstack.live.monitor.LiveStatus`). ``on_live(url)``: called once the
    bridge of ``opt.live`` listens (``seatstack bench --live`` connects its viewer there).

    Raises LaunchError (after stopping everything) when a node fails at start-up.
    """
    params = build_params(opt)
    # the managed nodes wait for the launcher's transitions (bring_up), but when composed
    managed = () if compose else MANAGED[opt.plant]
    for name in managed:
        params[name]["ros__parameters"]["autostart"] = False
    params["recorder"]["ros__parameters"]["bag_dir"] = str(run_dir / "graph")
    params["comfort_monitor"]["ros__parameters"]["bag_dir"] = str(run_dir / "comfort")
    params_file = write_params(params, run_dir / "params.yaml")
    env = graph_env(network, domain_id, lockstep=opt.lockstep)
    launcher = ProcessLauncher(params_file, run_dir / "logs", opt.namespace, env)
    drive_s = opt.drive_duration_s()
    interrupted = False
    live = None
    clients = contextlib.ExitStack()          # the bring-up client, kept until the end
    if progress if status is None else status:
        from seatstack.live.monitor import LiveStatus
        live = LiveStatus(env, drive_s, opt.speed_kmh, opt.namespace)
    try:
        if opt.live:
            launcher.start(BRIDGE_NODE.name, BRIDGE_NODE.module)
            url = _bridge_url(launcher)
            where = (" on every interface: connect to this machine's address"
                     if url.startswith("ws://0.0.0.0:") else "")
            print(f"live view: {url}{where} (Foxglove app: Open connection, Foxglove "
                  "WebSocket; read-only)", flush=True)
            if on_live is not None:
                on_live(url)
        if compose:
            launcher.start("composed", "seatstack.nodes.composed")
            main_proc = launcher.get("composed")
        elif opt.plant == "canopen":
            _start_canopen(launcher, opt, params, run_dir)
            write_params(params, params_file)
            for node in graph_nodes("canopen"):
                launcher.start(node.name, node.module)
            main_proc = launcher.get("seat_canopen")
        elif opt.plant == "driver":
            _emulator_key(params, run_dir)
            port = _start_emulator(launcher, opt, params)
            params["seat_driver"]["ros__parameters"]["port"] = port
            write_params(params, params_file)
            for node in graph_nodes("driver"):
                launcher.start(node.name, node.module)
            main_proc = launcher.get("seat_driver")
        else:
            for node in graph_nodes("sim"):
                launcher.start(node.name, node.module)
            main_proc = launcher.get("seat_sim")
        if live is not None:
            live.__enter__()
        if managed:    # False if a process failed: _watch returns, and it is reported below
            bring_up(launcher, managed, STARTUP_LIMIT_S,
                     log=print if progress else (lambda _m: None), stack=clients)
        # lockstep runs as fast as the graph can go: slower than real time on a loaded machine
        _watch(launcher, main_proc, drive_s, extra_wait_s + (19 * drive_s if opt.lockstep
                                                              else 0.0))
        bad = launcher.failed()
        if bad:
            p = bad[0]
            raise LaunchError(f"node {p.name} exited with code {p.popen.returncode}: "
                              f"{p.last_error() or 'see ' + str(p.log_path)}")
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        if interrupted:
            # Ctrl-C / SIGTERM: every node at once (each closes its bag; the recorder drains
            # what is still queued), so the whole graph is down within ~2 s. A second Ctrl-C
            # must not abort this and leave nodes behind (they run in their own sessions).
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            if live is not None:
                live.__exit__()
            clients.close()
        finally:
            _stop_graph(launcher, interrupted)
            (run_dir / "link.key").unlink(missing_ok=True)     # this run's key, if any
    return {p.name: p.popen.returncode for p in launcher.procs}


def _stop_graph(launcher: ProcessLauncher, interrupted: bool) -> None:
    """Stop every process of the graph (see launch_graph)."""
    if interrupted:
        launcher.stop(timeout_s=5.0)
    else:
        # stop the producers first (each waits until the recorder has acknowledged what it
        # sent), the recorder last, with time to write what it still holds: on a loaded
        # machine it may be seconds behind, and a SIGKILL would lose its open chunk
        names = [p.name for p in launcher.procs]
        launcher.stop([n for n in names if n not in ("recorder", "comfort_monitor")],
                      timeout_s=10.0)
        launcher.stop(["comfort_monitor"], timeout_s=10.0)
        launcher.stop(timeout_s=RECORDER_STOP_S)


def _emulator_key(params: dict, run_dir: Path) -> None:
    """Protocol version 2 for the emulator this run starts: without a key file of its own
    (and without ``insecure_link``), a fresh 256-bit key for this run, mode 0600, which the
    driver and the emulator share (only its path is in the params file)."""
    drv = params["seat_driver"]["ros__parameters"]
    if drv.get("insecure_link") or drv.get("key_file"):
        return
    from seat_hardware.secure import write_key_file
    path = run_dir / "link.key"
    write_key_file(path, force=True)
    drv["key_file"] = str(path)


def _start_emulator(launcher: ProcessLauncher, opt: RunOptions, params: dict) -> int:
    """Start the hardware emulator (no ROS) and return the UDP port it listens on."""
    import subprocess
    log_path = launcher.log_dir / "emulator.log"
    log = open(log_path, "w")
    from seatstack.launch.processes import NodeProcess, die_with_parent
    # like the nodes, it gets SIGTERM when the launcher dies (it stops stepping and exits)
    p = subprocess.Popen(emulator_args(opt, params), stdout=log, stderr=subprocess.STDOUT,
                         env=launcher.env, start_new_session=True,
                         preexec_fn=die_with_parent())
    log.close()
    proc = NodeProcess("emulator", p, log_path)
    launcher.procs.append(proc)
    port = _await_log(proc, r"listening on udp [\d.]+:(\d+)", 60.0,
                      lambda: f"hardware emulator exited: {proc.last_error()}",
                      f"hardware emulator did not start within 60 s; see {log_path}")
    return int(port)


def _start_canopen(launcher: ProcessLauncher, opt: RunOptions, params: dict,
                   run_dir: Path) -> None:
    """Start the CAN hub and the emulated drive (no ROS); point the driver at the hub."""
    from seatstack.launch.canopen import drive_args, hub_args
    hub = _start_aux(launcher, "can_hub", hub_args(run_dir, params))
    port = int(_await_log(hub, r"socketcand tcp [\d.]+:(\d+)", 60.0,
                          lambda: f"CAN hub exited: {hub.last_error()}",
                          f"the CAN hub did not listen within 60 s; see {hub.log_path}"))
    params["seat_canopen"]["ros__parameters"]["bus_options"] = \
        f"host=127.0.0.1,port={port},tcp_tune=true"
    drive = _start_aux(launcher, "can_drive", drive_args(opt, params, port, run_dir))
    _await_log(drive, r"drive: (ready)", 120.0,
               lambda: f"emulated drive exited: {drive.last_error()}",
               f"the emulated drive did not start within 120 s; see {drive.log_path}")


def _start_aux(launcher: ProcessLauncher, name: str, args: list[str]):
    """A non-ROS process of the graph, with its log in logs/NAME.log; SIGTERM when the
    launcher dies."""
    import subprocess
    from seatstack.launch.processes import NodeProcess, die_with_parent
    log_path = launcher.log_dir / f"{name}.log"
    with open(log_path, "w") as log:
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=launcher.env,
                             start_new_session=True, preexec_fn=die_with_parent())
    proc = NodeProcess(name, p, log_path)
    launcher.procs.append(proc)
    return proc


def _bridge_url(launcher: ProcessLauncher, limit_s: float = 60.0) -> str:
    """The bridge's ``ws://host:port``, from its log line, once it listens."""
    proc = launcher.get(BRIDGE_NODE.name)
    return _await_log(proc, r"Foxglove WebSocket server on (ws://[\d.]+:\d+)", limit_s,
                      lambda: f"node {BRIDGE_NODE.name} exited with code "
                              f"{proc.popen.returncode}: {proc.last_error()}",
                      f"the Foxglove bridge did not listen within {limit_s:.0f} s; see "
                      f"{proc.log_path}")


def _await_log(proc, pattern: str, limit_s: float, exited, too_late: str) -> str:
    """The first group of ``pattern`` in ``proc``'s log, once it appears; LaunchError
    ``exited()`` if the process ends first, ``too_late`` after ``limit_s`` [s]."""
    import re
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        m = re.search(pattern, proc.log_path.read_text(errors="replace"))
        if m:
            return m.group(1)
        if not proc.alive:
            raise LaunchError(exited())
        time.sleep(0.1)
    raise LaunchError(too_late)


#: longest start-up (imports, discovery) before the plant steps [s]; the plant itself gives
#: up after its wait_for_graph_s (30 s) once it runs
STARTUP_LIMIT_S = 240.0


def _stepping(log_path) -> bool:
    """True once the plant's log says it steps (the drive clock starts there)."""
    try:
        with open(log_path, "rb") as fh:
            return b"graph complete: stepping" in fh.read()
    except OSError:
        return False


def _watch(launcher: ProcessLauncher, main_proc, drive_s: float, extra_wait_s: float) -> None:
    """Wait for the plant to end the drive. The time limit counts from its first step:
    start-up on a loaded machine (imports alone) can take longer than the drive."""
    t0 = time.monotonic()
    limit = STARTUP_LIMIT_S
    started = False
    while main_proc.alive:
        if launcher.failed():
            return
        # only the plant (and the emulator at the end of its drive) ends by itself: another
        # node that exits, even with code 0, is lost
        for p in launcher.procs:
            if p is not main_proc and p.name != "emulator" and not p.alive:
                why = (p.popen.returncode and p.last_error()) or f"see {p.log_path}"
                raise LaunchError(f"node {p.name} exited with code {p.popen.returncode} "
                                  f"during the drive: {why}")
        el = time.monotonic() - t0
        if not started and _stepping(main_proc.log_path):
            started, t0, el, limit = True, time.monotonic(), 0.0, drive_s + extra_wait_s
        if el > limit:
            what = ("the drive did not finish within" if started
                    else "the plant did not start stepping within")
            raise LaunchError(f"{what} {limit:.0f} s; see {launcher.log_dir}")
        time.sleep(0.1)


def _extra(args) -> dict:
    """{node: {param: value}} the CLI sets beyond RunOptions' own fields."""
    extra: dict = {}
    if args.storage_preset:
        extra["recorder"] = {"storage_preset_profile": args.storage_preset}
    if args.level_corner is not None:
        extra["lqr_controller"] = {"level_corner_hz": args.level_corner}
    return extra


def run(args) -> int:
    opt = RunOptions(road=args.road, speed_kmh=args.speed, controller=args.controller,
                     duration_s=args.duration, distance_m=args.distance, seed=args.seed,
                     bag=args.bag, params=args.params, road_csv=args.road_csv,
                     road_events=tuple(args.road_events),
                     namespace=args.namespace, plant=args.plant, estimator=args.estimator,
                     no_state=args.no_state,
                     rt=args.rt, lockstep=args.lockstep, live=args.live,
                     live_port=args.live_port, network=args.network,
                     extra=_extra(args))
    # SIGTERM (systemd, docker stop, kill) stops the graph like Ctrl-C instead of killing
    # only the launcher and leaving its nodes running. SIGINT is Ctrl-C even when the parent
    # started us with it ignored or blocked (a shell's background job, a supervisor): the
    # launcher must always be able to take its graph down.
    signal.signal(signal.SIGTERM, lambda *_: _interrupt())
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    params = build_params(opt)              # validate everything before creating anything
    estimator = opt.estimator_in(params)
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise LaunchError(f"--domain-id must be 0..232 (0..101 avoids the ephemeral ports), "
                          f"got {args.domain_id}")
    run_dir = prepare_run_dir(args.bag, opt)
    events = params["road_profile"]["ros__parameters"]["road_events"]
    print(f"seatstack run: road {opt.road if not opt.road_csv else opt.road_csv}"
          f"{f' + events {events}' if events else ''}, "
          f"{opt.speed_kmh:g} km/h, controller {opt.controller}"
          f"{'' if estimator == 'none' else f' on a {estimator} estimate'}, "
          f"{opt.drive_duration_s():.1f} s drive, seed {opt.seed}, plant {opt.plant}"
          f"{' (composed)' if args.compose else ''}"
          f"{', lockstep (simulated time)' if opt.lockstep else ''}")
    print(_rt_line(opt.rt, opt.lockstep))
    print(f"run directory: {run_dir}")
    launch_graph(opt, run_dir, compose=args.compose, network=args.network,
                 domain_id=args.domain_id, progress=not args.quiet)
    from seat_analysis.summary import print_summary, summarize_run
    ctl = params["lqr_controller"]["ros__parameters"]
    summary = summarize_run(run_dir, opt, offline=not args.no_offline, estimator=estimator,
                            kalman_design_speed_kmh=ctl.get("kalman_design_speed_kmh", 80.0),
                            kalman_force_sensor=ctl.get("kalman_force_sensor", False),
                            level_corner_hz=ctl.get("level_corner_hz"))
    print_summary(summary)
    return 0


def _rt_line(rt: bool, lockstep: bool = False) -> str:
    """One line on the real-time profile: on (and why it is permitted), or why not."""
    if not rt:
        return "real-time profile: off (--no-rt): normal scheduling"
    if lockstep:
        return ("real-time profile: off in lockstep (its result does not depend on the "
                "scheduling): normal scheduling")
    from seat_common.node import rt_permission
    ok, why = rt_permission(80)
    if ok:
        return f"real-time profile: on ({why} may use SCHED_FIFO)"
    return (f"real-time profile: requested but not permitted ({why}); the nodes warn and "
            "run with normal scheduling")


def _interrupt():
    raise KeyboardInterrupt

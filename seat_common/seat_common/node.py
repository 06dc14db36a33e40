"""Shared rclpy plumbing for the stack's nodes: parameters from specs, QoS, diagnostics,
real-time settings and a ``main`` wrapper with clean shutdown. No physics here.
"""
from __future__ import annotations

import gc
import os
import signal
import socket
import sys
import threading
from typing import Callable, Iterable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .interfaces import TOPICS, QosSpec
# the lockstep constants live in seat_common.lockstep (no rclpy); re-exported for the nodes
from .lockstep import (LOCKSTEP_CLOCK_PARAM, LOCKSTEP_FLUSH_S, LOCKSTEP_FLUSH_STEPS,  # noqa: F401
                       LOCKSTEP_STALL_S, LOCKSTEP_WAIT_ANSWER, LOCKSTEP_WAIT_DEVICE,
                       LOCKSTEP_WAIT_READERS, LOCKSTEP_WAIT_ROAD)
from .paramspec import ParamSpec, ParamSpecError, validate_value

__all__ = ["qos_profile", "mark_finished", "declare_params", "check_unknown_overrides", "param_values",
           "Diagnostics", "apply_rt_settings", "apply_rt_params", "middleware_threads", "rt_permission",
           "flush_publishers",
           "run_node", "StartupError", "OK", "WARN", "ERROR", "reject_invalid", "run_nodes"]

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class StartupError(ValueError):
    """A node cannot start as configured (bad parameter, file, ...)."""


def qos_profile(spec: QosSpec) -> QoSProfile:
    """rclpy QoS for a :class:`seat_common.interfaces.QosSpec`."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


def _descriptor(spec: ParamSpec, read_only: bool = True) -> ParameterDescriptor:
    desc = spec.description + (f" [{spec.unit}]" if spec.unit else "")
    if spec.choices:
        desc += f" (one of: {', '.join(spec.choices)})"
    d = ParameterDescriptor(description=desc, read_only=read_only)
    if spec.kind is float and (spec.lo is not None or spec.hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(spec.lo if spec.lo is not None else -1e300),
            to_value=float(spec.hi if spec.hi is not None else 1e300), step=0.0)]
    elif spec.kind is int and (spec.lo is not None or spec.hi is not None):
        d.integer_range = [IntegerRange(
            from_value=int(spec.lo if spec.lo is not None else -(2**62)),
            to_value=int(spec.hi if spec.hi is not None else 2**62), step=1)]
    return d


def declare_params(node: Node, specs: Iterable[ParamSpec],
                   dynamic: Iterable[str] = ()) -> dict[str, object]:
    """Declare every spec on ``node`` and validate the values; return ``{name: value}``.

    Every parameter is ``read_only`` (a change at run time is refused with rclpy's reason)
    except those named in ``dynamic``: the node must act on a change of those.
    Raises :class:`StartupError` naming the parameter when a value (from a params file or
    ``-p``) is invalid, and when a params-file key is not declared by this node.
    """
    specs = tuple(specs)
    dynamic = set(dynamic)
    _accept_integers_for_floats(node, specs)
    out = {}
    for spec in specs:
        default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        try:
            if isinstance(default, list) and not default:
                from rclpy.parameter import Parameter
                p = node.declare_parameter(spec.name, Parameter.Type.DOUBLE_ARRAY,
                                           _descriptor(spec, spec.name not in dynamic))
            else:
                p = node.declare_parameter(spec.name, default,
                                           _descriptor(spec, spec.name not in dynamic))
        except Exception as exc:  # rclpy raises several exception types here
            raise StartupError(f"{node.get_name()}: parameter {spec.name}: "
                               f"{str(exc).splitlines()[0]}") from None
        value = p.value
        if value is None and isinstance(default, list):
            value = []
        if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
            value = list(value)
        if spec.kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            out[spec.name] = validate_value(spec, value, node.get_name())
        except ParamSpecError as exc:
            raise StartupError(str(exc)) from None
    check_unknown_overrides(node, specs)
    node.add_on_set_parameters_callback(lambda params: reject_invalid(node, specs, params))
    return out


def _accept_integers_for_floats(node: Node, specs: tuple[ParamSpec, ...]) -> None:
    """Let an integer override (``-p duration_s:=20``, ``20`` in a params file) set a float
    parameter, as the launcher's validation does: rclpy refuses it for a parameter declared
    from a float default ("expecting type 'DOUBLE'"). Each such override becomes a float
    before it is declared. This rewrites ``Node._parameter_overrides``, the rclpy internal
    that :func:`check_unknown_overrides` reads too (its seam test: tests/test_layers.py)."""
    from rclpy.parameter import Parameter
    overrides = getattr(node, "_parameter_overrides", None)
    if overrides is None:
        raise RuntimeError("rclpy changed: Node._parameter_overrides is gone; update "
                           "seat_common.node._accept_integers_for_floats")
    for spec in specs:
        p = overrides.get(spec.name)
        if spec.kind is float and p is not None and p.type_ == Parameter.Type.INTEGER:
            overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE, float(p.value))


def reject_invalid(node: Node, specs, params) -> SetParametersResult:
    """Runtime ``ros2 param set`` validation: refuse out-of-spec values with a reason."""
    by_name = {s.name: s for s in specs}
    for p in params:
        spec = by_name.get(p.name)
        if spec is None:
            continue
        value = p.value
        if type(value).__name__ == "array" or isinstance(value, tuple):
            value = list(value)
        try:
            validate_value(spec, value, node.get_name())
        except ParamSpecError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
    return SetParametersResult(successful=True)


def check_unknown_overrides(node: Node, specs: Iterable[ParamSpec]) -> None:
    """Refuse parameter overrides (params file or -p) that this node does not declare.

    rclpy silently ignores undeclared overrides; a typo must not run the defaults. This reads
    the node's override table (``Node._parameter_overrides``, an rclpy internal kept behind
    this one function; tests/test_layers.py::test_unknown_override_seam_matches_rclpy fails
    loudly if it changes).
    """
    declared = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
    overrides = getattr(node, "_parameter_overrides", None)
    if overrides is None:
        raise RuntimeError("rclpy changed: Node._parameter_overrides is gone; update "
                           "seat_common.node.check_unknown_overrides")
    unknown = sorted(set(overrides) - declared)
    if unknown:
        raise StartupError(f"{node.get_name()}: unknown parameter {unknown[0]!r} (declared: "
                           f"{', '.join(sorted(s.name for s in specs))})")


def param_values(node: Node, names: Iterable[str]) -> dict[str, object]:
    return {n: node.get_parameter(n).value for n in names}


class Diagnostics:
    """Publishes one DiagnosticStatus per node on /diagnostics (hardware_id = node name)."""

    def __init__(self, node: Node, topic: str = "/diagnostics", hardware_id: str = ""):
        from .interfaces import RECORDED_PUB
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, topic, qos_profile(RECORDED_PUB))
        self.publisher = self._pub
        self._hw = hardware_id or node.get_fully_qualified_name()

    def publish(self, level: int, message: str, values: dict[str, object],
                name: str | None = None) -> DiagnosticArray:
        """Publish one status; returns the published message (e.g. to log it)."""
        status = DiagnosticStatus(
            level=bytes([level]) if isinstance(level, int) else level,
            name=name or f"seatstack: {self._node.get_name()}",
            message=message,
            hardware_id=self._hw,
            values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray()
        arr.header.stamp = self._node.get_clock().now().to_msg()
        arr.status = [status]
        self._pub.publish(arr)
        return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


#: mlockall flags: MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT. ONFAULT locks each page when it is
#: first touched instead of faulting in every mapped page at once: without it each 1 kHz
#: process held ~700 MB resident (all of LLVM, numpy, scipy and every thread's 8 MB stack,
#: mapped but never used); with it the loop's pages, touched during warm-up, stay locked and
#: the RSS is what the process really uses (docs/performance.md).
MCL_FLAGS = 1 | 2 | 4
_MCL_FALLBACK = 1 | 2   # kernels before 4.4 refuse MCL_ONFAULT with EINVAL


def rt_permission(priority: int = 99) -> tuple[bool, str]:
    """May this process use SCHED_FIFO at ``priority``? ``(yes, why)`` -- root, CAP_SYS_NICE,
    or an RLIMIT_RTPRIO that covers the priority. No side effects."""
    import resource
    if os.geteuid() == 0:
        return True, "root"
    try:
        with open("/proc/self/status") as fh:
            cap = next((int(line.split()[1], 16) for line in fh if line.startswith("CapEff:")),
                       0)
        if cap & (1 << 23):              # CAP_SYS_NICE
            return True, "CAP_SYS_NICE"
    except OSError:
        pass
    soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if soft == resource.RLIM_INFINITY or soft >= priority:
        return True, f"RLIMIT_RTPRIO {soft}"
    return False, f"not root, no CAP_SYS_NICE, RLIMIT_RTPRIO {soft} < {priority}"


def apply_rt_settings(node: Node, rt_priority: int, cpu_affinity: int, lock_memory: bool,
                      thread_native_id: int | None = None, *, middleware_priority: int = 0,
                      executor_priority: int = 0, nice: int = 0) -> list[str]:
    """Apply SCHED_FIFO / affinity / mlockall / nice when permitted; warn (not fail) otherwise.

    ``rt_priority`` and ``cpu_affinity`` apply to the calling (loop) thread, ``lock_memory``
    (:data:`MCL_FLAGS`) and ``nice`` to the process (every thread it has now; later threads
    inherit it). ``middleware_priority`` puts the process's middleware threads (see
    :func:`middleware_threads`) under SCHED_FIFO, ``executor_priority`` its main thread; both
    stay unpinned, so they run on whichever core is free. Returns the settings that took
    effect; whatever could not be applied is reported in one WARN line, and the node runs on.
    """
    done: list[str] = []
    failed: list[str] = []
    if cpu_affinity >= 0:
        try:
            os.sched_setaffinity(0, {cpu_affinity})
            done.append(f"affinity=cpu{cpu_affinity}")
        except (OSError, ValueError) as exc:
            failed.append(f"cpu_affinity {cpu_affinity} ({exc})")
    if lock_memory:
        try:
            import ctypes
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            flags = MCL_FLAGS
            rc = libc.mlockall(flags)
            if rc != 0 and ctypes.get_errno() == 22:     # EINVAL: no MCL_ONFAULT here
                flags = _MCL_FALLBACK
                rc = libc.mlockall(flags)
            if rc != 0:
                err = ctypes.get_errno()
                raise OSError(err, os.strerror(err))
            done.append("mlockall" + ("(onfault)" if flags & 4 else ""))
        except OSError as exc:
            failed.append(f"lock_memory (mlockall: {exc.strerror or exc})")
    if nice:
        try:
            for tid in _threads():
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            done.append(f"nice={nice}")
        except OSError as exc:
            failed.append(f"nice {nice} ({exc.strerror or exc})")
    jobs = [("rt_priority", rt_priority, [thread_native_id or 0], "SCHED_FIFO:{p}"),
            ("rt_middleware_priority", middleware_priority, middleware_threads(),
             "middleware SCHED_FIFO:{p} ({n} threads)"),
            ("rt_executor_priority", executor_priority, [os.getpid()], "executor SCHED_FIFO:{p}")]
    for name, prio, tids, label in jobs:
        if prio <= 0:
            continue
        if not tids:
            failed.append(f"{name} {prio} (no middleware threads named dds.*: another RMW?)")
            continue
        try:
            for tid in tids:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
            done.append(label.format(p=prio, n=len(tids)))
        except OSError as exc:
            failed.append(f"{name} {prio} (SCHED_FIFO: {exc.strerror or exc})")
    if failed:
        ok, why = rt_permission(max(rt_priority, middleware_priority, executor_priority, 1))
        node.get_logger().warning(
            "real-time settings not applied: " + "; ".join(failed)
            + ("" if ok else f" -- {why}") + "; running with normal scheduling")
    return done


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [os.getpid()]


def apply_rt_params(node: Node, cfg: dict, thread_native_id: int | None = None, *,
                    process: bool = True, thread: bool = True) -> list[str]:
    """:func:`apply_rt_settings` with the node's ``RT_PARAMS`` values (seat_sim.paramspec).

    ``process``: the process-wide part (mlockall, nice, middleware and executor priorities);
    ``thread``: the calling loop thread's (affinity, SCHED_FIFO). A node applies the process
    part before it creates the endpoints that its peers wait for, and the thread part when
    its loop starts.
    """
    return apply_rt_settings(
        node, cfg["rt_priority"] if thread else 0, cfg["cpu_affinity"] if thread else -1,
        cfg["lock_memory"] and process, thread_native_id,
        middleware_priority=cfg["rt_middleware_priority"] if process else 0,
        executor_priority=cfg["rt_executor_priority"] if process else 0,
        nice=cfg.get("nice", 0) if process else 0)


def flush_publishers(publishers, timeout_s: float = 10.0) -> list[str]:
    """Wait until every reliable reader (the recorder, the monitor) has acknowledged all that
    ``publishers`` sent, at most ``timeout_s`` [s] in all; return the topics not acknowledged.

    A process that exits with samples still unacknowledged takes them with it: a reader that
    lagged behind (a loaded machine) never gets the end of the drive. Best-effort readers do
    not acknowledge and are not waited for.
    """
    from rclpy.duration import Duration
    import time as _time
    deadline = _time.monotonic() + timeout_s
    now = Duration(nanoseconds=0)
    missing = []
    for pub in publishers:
        # polled, not one blocking call: rclpy holds the GIL inside wait_for_all_acked, and
        # the process's other threads (the driver's command thread) must run meanwhile
        try:
            while not pub.wait_for_all_acked(now):
                if _time.monotonic() >= deadline:
                    missing.append(pub.topic_name)
                    break
                _time.sleep(0.001)
        except Exception:            # destroyed meanwhile, or the context is gone
            missing.append(getattr(pub, "topic_name", "?"))
    return missing


def unacknowledged(publishers) -> list[str]:
    """The topics of ``publishers`` that some reliable reader has not acknowledged all of
    yet (a look, no wait): what a flush_publishers in progress is waiting for."""
    from rclpy.duration import Duration
    zero = Duration(nanoseconds=0)
    out = []
    for pub in publishers:
        try:
            if not pub.wait_for_all_acked(zero):
                out.append(pub.topic_name)
        except Exception:            # destroyed meanwhile, or the context is gone
            continue
    return out


def middleware_threads() -> list[int]:
    """Thread ids of this process's Fast DDS threads (``dds.shm.<port>``, ``dds.udp.<port>``,
    ``dds.ev.<n>``, ...: the receive threads that move a sample into a reader)."""
    out = []
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                if f.read().startswith("dds."):
                    out.append(int(tid))
        except OSError:          # the thread ended meanwhile
            continue
    return out


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM, shut down cleanly.

    A :class:`StartupError` (or another ValueError from the core) prints one ``ERROR:`` line
    and returns 2 before anything is published.
    """
    return run_nodes([factory], args)


def run_nodes(factories: list[Callable[[], Node]], args: list[str] | None = None) -> int:
    """Like :func:`run_node` for several nodes on one SingleThreadedExecutor (--compose).

    The process ends here with the exit code once everything has shut down (see
    :func:`_leave`): a node's ``main`` never returns.

    Spinning stops when any node sets ``finished`` (e.g. the simulator at the end of the
    drive); every node's ``on_exit`` then runs, in reverse order of creation.
    """
    # The GIL hand-over interval defaults to 5 ms: far too long for a 1 kHz loop thread
    # sharing the interpreter with the executor thread. 100 us bounds that wait.
    sys.setswitchinterval(1e-4)
    # Our own SIGINT/SIGTERM handling (not rclpy's), so the context is still valid while the
    # nodes shut down: final diagnostics get published and bags get closed.
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args if args is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[Node] = []
    signal.signal(signal.SIGTERM, lambda *_: _request_stop())
    signal.signal(signal.SIGINT, lambda *_: _request_stop())
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    code = 0
    try:
        try:
            for f in factories:
                nodes.append(f())
        except (StartupError, ValueError, FileNotFoundError) as exc:
            print(f"ERROR: {exc}", file=sys.stderr, flush=True)
            code = 2
            # nothing was published or recorded, so nothing can be lost: if the middleware's
            # shutdown hangs (seen once in ~60 concurrent refused starts: the process spun at
            # 80 % CPU after its ERROR line and ignored SIGTERM), exit anyway
            _exit_after(5.0, code)
            return code
        executor = SingleThreadedExecutor()
        for n in nodes:
            executor.add_node(n)
        for n in nodes:
            if hasattr(n, "on_spin_start"):
                n.on_spin_start()
        gc.collect()
        if all(getattr(n, "cfg", {}).get("freeze_gc", False) for n in nodes):
            gc.freeze()   # start-up objects leave the collector's generations (no scans)
        # spin until shutdown, or until a node says it is finished (e.g. end of drive). The
        # executor sleeps until there is work: a signal or mark_finished() wakes it through a
        # guard condition (each idle wake-up of rclpy's executor costs ~1 ms of Python; a
        # 50 ms poll took 1.4 % of a core per process).
        wake = _wake_on_signals(nodes[0])
        for n in nodes:
            n.wake_executor = wake.trigger
        while rclpy.ok() and not _STOP.is_set() \
                and not any(getattr(n, "finished", False) for n in nodes):
            executor.spin_once(timeout_sec=_SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for n in reversed(nodes):
            if hasattr(n, "on_exit"):
                try:
                    n.on_exit()
                except Exception as exc:  # keep shutting down; say what failed
                    print(f"WARNING: shutdown of {n.get_name()}: {exc}", file=sys.stderr)
            code = code or int(getattr(n, "exit_code", 0) or 0)
            n.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    _leave(code)
    return code               # not reached: _leave ends the process


def _leave(code: int) -> None:
    """End the process now that every node has shut down (bags closed, last messages
    acknowledged, rclpy shut down): flush the streams and ``os._exit(code)``.

    The interpreter's own finalisation is skipped on purpose. Once (1 of 5 suite runs), a
    recorder that had closed its bag cleanly never finished exiting: the 30 s hard-exit
    timer could not run, so the hang was in finalisation, past the point where Python
    threads run (C++ destructors of the middleware). SIGALRM then ended it with -14
    instead of 0. Nothing of ours is left to do at that point.
    """
    try:
        signal.set_wakeup_fd(-1)
    except ValueError:
        pass
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass
    os._exit(code)


#: Longest sleep of the spin loop [s] when nothing wakes it (a backstop only).
_SPIN_TIMEOUT_S = 1.0
_WAKE_SOCKETS: list = []


def mark_finished(node: Node) -> None:
    """Say that ``node`` is done (e.g. end of drive): :func:`run_nodes` stops spinning and
    shuts the process down cleanly. Safe from any thread."""
    node.finished = True
    wake = getattr(node, "wake_executor", None)
    if wake is not None:
        wake()


def _wake_on_signals(node: Node):
    """A guard condition that wakes the executor, triggered by every signal delivered.

    Python runs a signal handler only when the main thread is back in the interpreter, and
    the main thread sleeps in the executor's wait. ``signal.set_wakeup_fd`` makes the C-level
    handler write a byte to a socket at once; a small thread waits on it and triggers the
    guard condition, the wait returns, and the handler (``_request_stop``) runs.
    """
    wake = node.create_guard_condition(lambda: None)
    r, w = socket.socketpair()
    w.setblocking(False)
    _WAKE_SOCKETS[:] = [r, w]      # alive as long as the process: the fd must stay open
    try:
        signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
    except ValueError:            # not the main thread (a test harness): poll at the timeout
        return wake

    def watch() -> None:
        while True:
            try:
                if not r.recv(64):
                    return
            except OSError:
                return
            try:
                wake.trigger()
            except Exception:      # destroyed at shutdown
                return

    threading.Thread(target=watch, name="signal_wakeup", daemon=True).start()
    return wake


def _exit_after(seconds: float, code: int) -> None:
    """Hard-exit the process with ``code`` unless it has exited by itself within ``seconds``;
    SIGALRM (default action: terminate) 3 s later is the backstop if a thread stuck in C code
    holds the GIL and the timer cannot run."""
    t = threading.Timer(seconds, lambda: os._exit(code))
    t.daemon = True
    t.start()
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(int(seconds) + 3)


#: set by the first SIGINT/SIGTERM; the spin loop of :func:`run_nodes` ends at its next turn
_STOP = threading.Event()


def _request_stop():
    # The first SIGINT/SIGTERM starts the clean shutdown. It sets a flag that the spin loop
    # reads (within its 50 ms turn) instead of raising KeyboardInterrupt from the handler: an
    # exception raised wherever the main thread happens to be can land inside rclpy's C++
    # conversion of a message it is taking, which then fails with pybind11's RuntimeError
    # "Unable to convert call argument" instead (seen: the plant exited 1 on a SIGINT).
    # Later signals (a second Ctrl-C, the parent-death SIGTERM, which the kernel may repeat as
    # the launcher's threads die) must not cut on_exit short: the bags' close, the
    # driver's passive command, the flushes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _exit_after(30.0, 1)      # a shutdown that hangs still ends, launcher or not
    _STOP.set()

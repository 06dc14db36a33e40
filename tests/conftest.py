"""Test-wide setup.

Every test run gets its own ROS 2 domain (ROS_DOMAIN_ID derived from the pid, in 1..100;
each pytest-xdist worker its own), localhost-only discovery and the graph's Fast DDS profile,
set in this process's environment before rclpy is imported, so every child process inherits
it. Use the ``procs`` fixture to start node processes: each gets
its own process group and is killed at teardown, so no process outlives a test.

Tiers (docs/testing.md): a test that starts any child process (node, CLI, colcon, emulator,
``python -c``) carries the ``ros`` or ``slow`` marker, so ``make check`` (``-m "not ros and
not slow"``) starts none. ``ProcessGuard`` below enforces it: in a test without either marker,
every way of starting a process fails the test, its fixtures' setup and teardown included.
"""
from __future__ import annotations

import _posixsubprocess
import multiprocessing.process
import multiprocessing.util
import os
import queue
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import pytest

#: the run's first domain, drawn once by the pytest process that starts the run and inherited
#: by its pytest-xdist workers, which take one domain each from it: gw0 the first, gw1 the next
_BASE = os.environ.setdefault("SEATSTACK_TEST_DOMAIN_BASE",
                              str(1 + (os.getpid() * 7 + random.randrange(1000)) % 100))
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
_DOMAIN = 1 + (int(_BASE) - 1 + (int(_WORKER[2:]) if _WORKER[2:].isdigit() else 0)) % 100
os.environ["ROS_DOMAIN_ID"] = str(_DOMAIN)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ["PYTHONUNBUFFERED"] = "1"
os.environ.setdefault("MPLBACKEND", "Agg")
# the graph's own Fast DDS profile (what `seatstack run` gives its nodes: localhost
# transports, a 2 s participant lease) for every node a test starts by hand too; without it a
# SIGKILLed reader stays matched for the default 20 s lease, and a plant in lockstep, which
# waits for its reliable readers' acks, waits on the dead one
from seatstack.launch.processes import fastdds_profile_file  # noqa: E402

os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(fastdds_profile_file(False)))


def ros_env(**extra: str) -> dict[str, str]:
    """The environment for a child process on this run's isolated domain."""
    env = dict(os.environ)
    env.update({k: str(v) for k, v in extra.items()})
    return env


class ProcessGroup:
    """Starts child processes in their own process groups; kills them all at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, args: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("env", ros_env())
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        kw.setdefault("text", True)
        p = subprocess.Popen(args, start_new_session=True, **kw)
        self.procs.append(p)
        return p

    def python(self, *args: str, **kw) -> subprocess.Popen:
        return self.start([sys.executable, *args], **kw)

    def stop_all(self, timeout_s: float = 5.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                p.wait(2)
            except subprocess.TimeoutExpired:
                pass


# -- the tier guard -----------------------------------------------------------------------------
#: the markers that allow a test to start child processes
PROCESS_MARKERS = ("ros", "slow")
GUARD_MESSAGE = "unmarked test started a process: mark it ros or slow"


def _first_arg(index: int) -> Callable[..., str]:
    return lambda *a, **k: repr(a[index]) if len(a) > index else ""


#: (object, attribute, how to show the call): every way this interpreter starts a process.
#: subprocess (run, Popen, check_output, os.popen, asyncio) goes through Popen._execute_child
#: and _posixsubprocess.fork_exec; os.spawn*, pty.fork and multiprocessing's fork start method
#: through os.fork/os.forkpty; multiprocessing's spawn/forkserver methods and its resource
#: tracker through util.spawnv_passfds; Process.start (Pool, ProcessPoolExecutor) is caught
#: before any of these. os.exec* would replace the pytest process itself.
_SPAWNERS: list[tuple[object, str, Callable[..., str]]] = [
    (subprocess.Popen, "_execute_child", _first_arg(1)),
    (subprocess, "_fork_exec", _first_arg(0)),
    (_posixsubprocess, "fork_exec", _first_arg(0)),
    (multiprocessing.process.BaseProcess, "start", lambda self, *a, **k: repr(self)),
    (multiprocessing.util, "spawnv_passfds", _first_arg(0)),
    (os, "system", _first_arg(0)),
    (os, "fork", _first_arg(0)),
    (os, "forkpty", _first_arg(0)),
    (os, "posix_spawn", _first_arg(0)),
    (os, "posix_spawnp", _first_arg(0)),
    *((os, name, _first_arg(1 if name.startswith("spawn") else 0))
      for name in ("spawnv", "spawnve", "spawnvp", "spawnvpe", "spawnl", "spawnle", "spawnlp",
                   "spawnlpe", "execv", "execve", "execvp", "execvpe", "execl", "execle",
                   "execlp", "execlpe")),
]


class ProcessStartedError(AssertionError):
    """Raised (and reported) when a test without a process marker starts a process."""


class ProcessGuard:
    """Pytest plugin: for a test marked neither ``ros`` nor ``slow``, each of its three phases
    (setup, with the module- and session-scoped fixtures it is the first to use; call;
    teardown) runs with every entry of _SPAWNERS replaced (pytest's MonkeyPatch) by a function
    that raises ProcessStartedError naming the test. The phase fails even if the code under
    test caught the error."""

    @staticmethod
    def allowed(item: pytest.Item) -> bool:
        return any(item.get_closest_marker(m) is not None for m in PROCESS_MARKERS)

    def _guarded(self, item: pytest.Item):
        if self.allowed(item):
            return (yield)
        seen: list[str] = []

        def refusal(owner: object, name: str, show: Callable[..., str]) -> Callable[..., None]:
            where = getattr(owner, "__name__", type(owner).__name__)

            def refuse(*args, **kwargs) -> None:
                try:
                    what = show(*args, **kwargs)
                except Exception:        # never let the description hide the refusal
                    what = "..."
                msg = f"{item.nodeid}: {GUARD_MESSAGE} ({where}.{name}({what}))"
                seen.append(msg)
                raise ProcessStartedError(msg)
            return refuse

        with pytest.MonkeyPatch.context() as mp:
            for owner, name, show in _SPAWNERS:
                if hasattr(owner, name):
                    mp.setattr(owner, name, refusal(owner, name, show))
            try:
                result = yield
            except ProcessStartedError:
                raise
            except BaseException as exc:
                if seen:                  # the refusal was caught and something else failed
                    raise ProcessStartedError(seen[0]) from exc
                raise
        if seen:                          # the refusal was caught and the test went on
            raise ProcessStartedError(seen[0])
        return result

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_setup(self, item: pytest.Item):
        return (yield from self._guarded(item))

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_call(self, item: pytest.Item):
        return (yield from self._guarded(item))

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_teardown(self, item: pytest.Item, nextitem: pytest.Item | None):
        return (yield from self._guarded(item))


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(ProcessGuard(), "seatstack_process_guard")


#: pytest-xdist groups (make test: ``-n 2 --dist loadgroup``). The real-time line: the files
#: whose graphs run on the wall clock (faults, soak, network namespaces, launcher death, the
#: graph's real-time drives, the recorder, bench), one after another on one worker, as in a
#: serial run, at the normal priority.
REALTIME_GROUP = "ros-realtime"
#: files without ``ros`` tests whose processes run on the wall clock too, in the same line:
#: the hardware emulator's real-time drive against a host in the test process (its watchdog
#: trips when the host is descheduled for 50 ms, which nice 10 beside a graph can do)
REALTIME_FILES = ("tests/test_hardware_protocol.py",)
#: The lockstep line: files whose graphs run in lockstep (simulated time: what they compute
#: does not depend on the scheduling) or in the test process, one after another on the other
#: worker, beside the real-time line, with the files without graphs. That worker runs at nice
#: ``BESIDE_NICE`` and its graphs with ``--no-rt``, so it takes only what the real-time line
#: leaves of the two cores.
LOCKSTEP_GROUP = "ros-lockstep"
LOCKSTEP_FILES = ("tests/test_analyze.py", "tests/test_bag_play_ros.py",
                  "tests/test_estimator_ros.py", "tests/test_swap_ros.py",
                  "tests/test_controller_node_ros.py", "tests/test_layers.py",
                  "tests/test_colcon.py", "tests/test_tiers.py", "tests/test_bad_inputs.py",
                  "tests/test_level_ros.py", "tests/test_clean_start_ros.py", "tests/test_lockstep_long_ros.py")
BESIDE_NICE = 10


def _file_of(item: pytest.Item) -> str:
    return item.nodeid.split("::")[0]


def _group_of(item: pytest.Item) -> str:
    mark = item.get_closest_marker("xdist_group")
    return mark.args[0] if mark and mark.args else ""


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The xdist groups above; a file without ``ros`` tests is a group of its own (a file
    stays whole, so its module fixtures run once). Without xdist, nothing changes."""
    ros_files = {_file_of(i) for i in items if i.get_closest_marker("ros")}
    for item in items:
        f = _file_of(item)
        group = (LOCKSTEP_GROUP if f in LOCKSTEP_FILES else
                 REALTIME_GROUP if f in ros_files or f in REALTIME_FILES else f)
        item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(autouse=True)
def _priority_of_the_line(request):
    """Under xdist, the real-time line's worker (and every process it starts) runs at the
    normal priority, any other at nice BESIDE_NICE. A serial run is left as it is."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    want = 0 if _group_of(request.node) == REALTIME_GROUP else BESIDE_NICE
    try:
        os.setpriority(os.PRIO_PROCESS, 0, want)
    except PermissionError:               # not root: a nice value can only go up
        pass
    yield


@pytest.fixture
def procs():
    group = ProcessGroup()
    yield group
    group.stop_all()


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    return _DOMAIN


def wait_line(proc: subprocess.Popen, needle: str, timeout_s: float) -> str:
    """Wait until a line of ``proc``'s stderr (rclpy's log) holds ``needle`` and return it;
    a reader thread keeps draining the pipe afterwards."""
    lines: queue.Queue = queue.Queue()

    def pump():
        for line in proc.stderr:
            lines.put(line)
        lines.put(None)
    threading.Thread(target=pump, daemon=True).start()
    deadline = time.monotonic() + timeout_s
    seen: list[str] = []
    while True:
        try:
            line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            line = None
        if line is not None and needle in line:
            return line
        if line is None:
            raise AssertionError(f"no {needle!r} in the node's log within {timeout_s} s "
                                 f"(rc {proc.poll()}):\n" + "".join(seen[-10:]))
        seen.append(line)

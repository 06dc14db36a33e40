"""The test tiers (docs/testing.md): a test marked neither ``ros`` nor ``slow`` cannot start a
process, so ``make check`` (``-m "not ros and not slow"``) starts none.

conftest's ProcessGuard is run on small test files in a nested, in-process pytest session
(``pytester.inline_run``, no child pytest). Every way of starting a process is tried from an
unmarked test and must fail that test with the guard's message naming it; the same calls from
a ``slow`` or ``ros`` test must work. While the nested session runs, this file's own tests are
guarded by the outer session too, so a spawner the inner guard missed is still refused (and
then fails the check on the test's name): nothing is ever forked here by an unmarked test.
"""
from __future__ import annotations

import os
import subprocess

import pytest

import conftest
from conftest import GUARD_MESSAGE, PROCESS_MARKERS, ProcessGuard

pytest_plugins = ["pytester"]

#: the nested session loads no third-party plugin: hypothesis's, for one, imports hypothesis
#: at the end of a session (seconds of assertion rewriting when bytecode is not cached)
NESTED_ARGS = ("-p", "no:cacheprovider", "-p", "no:hypothesispytest", "-p", "no:pytest_cov",
               "-p", "no:rerunfailures", "-p", "no:repeat", "-p", "no:colcon_core_warnings_stderr",
               "-W", "error::pytest.PytestUnknownMarkWarning")
INI = "[pytest]\nmarkers =\n    ros: starts ROS nodes\n    slow: starts other processes\n"

#: an unmarked test for each way of starting a process; each must fail with the message
SPAWNERS = '''
import asyncio
import multiprocessing
import multiprocessing.util
import os
import pty
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import pytest


def test_subprocess_run():
    subprocess.run(["true"])

def test_subprocess_popen():
    subprocess.Popen(["true"]).wait()

def test_check_output_shell():
    subprocess.check_output("true", shell=True)

def test_os_system():
    os.system("true")

def test_os_popen():
    os.popen("true").read()

def test_asyncio_subprocess():
    async def main():
        p = await asyncio.create_subprocess_exec("true")
        await p.wait()
    asyncio.run(main())

def test_os_fork():
    if os.fork() == 0:
        os._exit(0)

def test_pty_fork():
    if pty.fork()[0] == 0:
        os._exit(0)

def test_posix_spawn():
    os.posix_spawn("/bin/true", ["true"], os.environ)

def test_posix_spawnp():
    os.posix_spawnp("true", ["true"], os.environ)

def test_os_spawnv():
    os.spawnv(os.P_WAIT, "/bin/true", ["true"])

def test_os_spawnlp():
    os.spawnlp(os.P_WAIT, "true", "true")

def test_os_execv():
    os.execv("/bin/true", ["true"])

def test_os_execlp():
    os.execlp("true", "true")

def test_multiprocessing_process():
    p = multiprocessing.Process(target=print)
    p.start()
    p.join()

def test_multiprocessing_spawn_context():
    p = multiprocessing.get_context("spawn").Process(target=print)
    p.start()
    p.join()

def test_multiprocessing_pool():
    with multiprocessing.Pool(1) as pool:
        pool.map(abs, [1])

def test_process_pool_executor():
    with ProcessPoolExecutor(1) as ex:
        ex.submit(abs, 1).result()

def test_spawnv_passfds():
    multiprocessing.util.spawnv_passfds(sys.executable, [sys.executable, "-c", "pass"], [])

def test_refusal_swallowed():
    try:
        subprocess.run(["true"])
    except Exception:
        pass

def test_refusal_swallowed_then_another_failure():
    try:
        subprocess.run(["true"])
    except BaseException:
        assert False, "something else"


@pytest.fixture(scope="module")
def module_process():
    subprocess.run(["true"])

def test_in_a_module_fixture(module_process):
    pass


@pytest.fixture
def teardown_process():
    yield
    subprocess.run(["true"])

def test_in_a_fixture_teardown(teardown_process):
    pass

def test_without_a_process():
    assert subprocess.PIPE == -1
'''

#: the same calls from marked tests: they run (after an unmarked test was refused)
MARKED = '''
import multiprocessing
import os
import subprocess

import pytest


def test_unmarked_first():
    subprocess.run(["true"])

@pytest.mark.slow
def test_slow_subprocess():
    assert subprocess.run(["true"]).returncode == 0

@pytest.mark.ros
def test_ros_subprocess():
    assert subprocess.run(["true"]).returncode == 0

@pytest.mark.slow
def test_slow_posix_spawn_and_multiprocessing():
    pid = os.posix_spawn("/bin/true", ["true"], os.environ)
    assert os.waitpid(pid, 0)[1] == 0
    p = multiprocessing.get_context("spawn").Process(target=int)
    p.start()
    p.join(30)
    assert p.exitcode == 0


@pytest.fixture(scope="module")
def module_process():
    return subprocess.run(["true"]).returncode

@pytest.mark.slow
def test_slow_first_user_of_a_module_fixture(module_process):
    assert module_process == 0


class TestMarkedClass:
    pytestmark = pytest.mark.slow

    def test_method(self):
        assert subprocess.run(["true"]).returncode == 0
'''

MODULE_MARKED = '''
import subprocess

import pytest

pytestmark = [pytest.mark.ros]


def test_module_marked():
    assert subprocess.run(["true"]).returncode == 0
'''


def _spawner_state() -> dict:
    return {(id(owner), name): getattr(owner, name, None) for owner, name, _ in conftest._SPAWNERS}


def _run(pytester: pytest.Pytester, **files: str):
    pytester.makeini(INI)
    pytester.makepyfile(**files)
    before = _spawner_state()
    rec = pytester.inline_run(*NESTED_ARGS, plugins=[ProcessGuard()])
    assert _spawner_state() == before, "the nested guard did not undo its patches"
    reports = [r for r in rec.getreports("pytest_runtest_logreport")]
    return rec, reports


def _failures(reports) -> dict[str, list]:
    out: dict[str, list] = {}
    for r in reports:
        if r.failed:
            out.setdefault(r.nodeid.split("::")[-1], []).append(r)
    return out


def test_every_way_of_starting_a_process_fails_an_unmarked_test(pytester):
    _, reports = _run(pytester, test_spawners=SPAWNERS)
    failed = _failures(reports)
    names = [ln[4:ln.index("(")] for ln in SPAWNERS.splitlines()
             if ln.startswith("def test_")]
    assert "test_without_a_process" not in failed
    for name in names:
        if name == "test_without_a_process":
            continue
        assert name in failed, f"{name} started a process unrefused"
        (r,) = failed[name]
        text = r.longreprtext
        assert f"test_spawners.py::{name}: {GUARD_MESSAGE}" in text, text[-1500:]
        assert "ProcessStartedError" in text
        expected_phase = {"test_in_a_module_fixture": "setup",
                          "test_in_a_fixture_teardown": "teardown"}.get(name, "call")
        assert r.when == expected_phase, (name, r.when)
    assert "something else" in failed["test_refusal_swallowed_then_another_failure"][0] \
        .longreprtext     # the other failure is chained, not hidden
    passed = {r.nodeid.split("::")[-1] for r in reports if r.when == "call" and r.passed}
    assert passed == {"test_without_a_process", "test_in_a_fixture_teardown"}   # its body ran


def test_the_message_names_the_call(pytester):
    _, reports = _run(pytester, test_one="import subprocess\n\n"
                      "def test_it():\n    subprocess.run(['true', 'arg'])\n")
    (r,) = [r for r in reports if r.failed]
    assert (f"test_one.py::test_it: {GUARD_MESSAGE} (Popen._execute_child(['true', 'arg']))"
            in r.longreprtext)


@pytest.mark.slow
def test_marked_tests_may_start_processes(pytester):
    """Starts real processes (``true``, a multiprocessing child): marked ``slow`` itself."""
    rec, reports = _run(pytester, test_marked=MARKED, test_module_marked=MODULE_MARKED)
    failed = _failures(reports)
    assert set(failed) == {"test_unmarked_first"}
    assert GUARD_MESSAGE in failed["test_unmarked_first"][0].longreprtext
    rec.assertoutcome(passed=6, failed=1)


def test_the_guard_is_active_in_this_session(request):
    assert request.config.pluginmanager.has_plugin("seatstack_process_guard")
    assert set(PROCESS_MARKERS) == {"ros", "slow"}
    assert request.node.get_closest_marker("slow") is None
    # this unmarked test runs with the spawners replaced (not called: that would fail it)
    for owner, name, _ in conftest._SPAWNERS:
        if hasattr(owner, name):
            assert getattr(owner, name).__qualname__.endswith("refusal.<locals>.refuse"), name
    assert subprocess.Popen.__init__ is not None and os.getpid() > 0

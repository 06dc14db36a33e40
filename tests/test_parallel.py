"""The job backend (seatstack/parallel.py): serial, and a real ``dask.distributed``
LocalCluster with 2 worker processes, give the same results in the same order; a worker
killed in the middle of a job is replaced and the job runs again, counted once; a user error
is reported by name and not retried; the options refuse bad input with one line.

The cluster tests start worker processes, so they are marked ``slow``.
"""
from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from cluster_helpers import first_time, local_cluster

from seat_common.errors import BagError
from seat_study.errors import StudyError
from seat_study.parallel import Backend, backend_from_args, map_jobs


# job functions live at module level: Dask pickles them by reference
def cube(x: int) -> int:
    return x ** 3


def fails_for_three(x: int) -> int:
    if x == 3:
        raise BagError("bag three: not an MCAP file")
    return x


def flaky(arg: tuple[int, str]) -> int:
    """Raises an unexpected error the first time it sees 2 (a marker file remembers)."""
    x, marker = arg
    if x == 2 and first_time(marker):
        raise RuntimeError("transient failure")
    return 10 * x


def kill_worker_once(arg: tuple[int, str, str]) -> int:
    """SIGKILLs its own worker process the first time it sees 3; logs every completion."""
    x, marker, log = arg
    if x == 3 and first_time(marker):
        os.kill(os.getpid(), signal.SIGKILL)
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(f"{x}\n")
    return x * x + 1


@pytest.fixture(scope="module")
def client():
    """One LocalCluster of 2 worker processes for the module (what ``--jobs 2`` makes)."""
    with local_cluster() as cl:
        yield cl


def test_serial_keeps_order_and_values():
    res = map_jobs(cube, [3, 1, 2], Backend("serial"), names=["a", "b", "c"])
    assert [(r.index, r.name, r.value, r.error) for r in res] == [
        (0, "a", 27, None), (1, "b", 1, None), (2, "c", 8, None)]


def test_serial_user_error_is_reported_not_raised():
    res = map_jobs(fails_for_three, range(5), Backend("serial"))
    assert [r.ok for r in res] == [True, True, True, False, True]
    assert res[3].error == "bag three: not an MCAP file"
    assert [r.value for r in res if r.ok] == [0, 1, 2, 4]


def test_serial_retries_an_unexpected_error(tmp_path):
    items = [(i, str(tmp_path / "m")) for i in range(4)]
    assert [r.value for r in map_jobs(flaky, items, Backend("serial"), retries=1)] == [
        0, 10, 20, 30]
    (tmp_path / "m").unlink()
    res = map_jobs(flaky, items, Backend("serial"), retries=0)
    assert res[2].error == "RuntimeError: transient failure"


@pytest.mark.slow
def test_cluster_equals_serial(client):
    items = list(range(40))
    serial = map_jobs(cube, items, Backend("serial"))
    dist = map_jobs(cube, items, Backend("local", workers=2), client=client)
    assert dist == serial
    for chunk in (1, 7, 40, 100):          # any task size: the same list, in order
        assert map_jobs(cube, items, Backend("local", workers=2), client=client,
                        chunk_size=chunk) == serial
    # the two workers really shared the jobs' host processes: two distinct worker pids
    assert len({w["pid"] if "pid" in w else k for k, w in
                client.scheduler_info()["workers"].items()}) == 2


@pytest.mark.slow
@pytest.mark.parametrize("chunk", [1, 4])
def test_cluster_user_error_named_and_rest_done(client, chunk):
    res = map_jobs(fails_for_three, range(6), Backend("local", workers=2), client=client,
                   names=[f"bag{i}" for i in range(6)], chunk_size=chunk)
    bad = [r for r in res if not r.ok]
    assert [(r.name, r.error) for r in bad] == [("bag3", "bag three: not an MCAP file")]
    assert [r.value for r in res if r.ok] == [0, 1, 2, 4, 5]


@pytest.mark.slow
def test_cluster_retries_an_unexpected_error(client, tmp_path):
    items = [(i, str(tmp_path / "m")) for i in range(5)]
    res = map_jobs(flaky, items, Backend("local", workers=2), client=client, retries=1)
    assert [r.value for r in res] == [0, 10, 20, 30, 40]
    assert (tmp_path / "m").exists()          # the failure really happened once


@pytest.mark.slow
@pytest.mark.parametrize("chunk", [1, 3])
def test_worker_killed_mid_job_is_rescheduled_and_counted_once(client, tmp_path, chunk):
    """With several items per task too: the killed task's items are all run again, and
    each is still counted once."""
    marker, log = str(tmp_path / "killed"), str(tmp_path / "done.log")
    items = [(i, marker, log) for i in range(8)]
    res = map_jobs(kill_worker_once, items, Backend("local", workers=2), client=client,
                   chunk_size=chunk)
    assert Path(marker).exists()              # a worker really died in job 3
    assert [r.value for r in res] == [i * i + 1 for i in range(8)], [r.error for r in res]
    assert [r.index for r in res] == list(range(8))
    assert sum(r.value for r in res) == sum(i * i + 1 for i in range(8))
    # Dask runs a job at least once: the killed worker's finished results that the client
    # had not fetched yet are computed again elsewhere (its log shows them twice). The
    # results are taken once per item all the same; what ran is a superset of the items.
    done = [int(x) for x in Path(log).read_text().split()]
    assert set(done) == set(range(8))
    assert done.count(3) == 1                 # the killed attempt never finished

def test_backend_options():
    assert backend_from_args(1, None) == Backend("serial")
    assert backend_from_args(4, None) == Backend("local", workers=4)
    assert backend_from_args(4, None, n_items=1) == Backend("serial")
    assert backend_from_args(8, None, n_items=3) == Backend("local", workers=3)
    assert backend_from_args(None, "tcp://h:8786") == Backend("dask", address="tcp://h:8786")
    with pytest.raises(StudyError, match="--jobs and --scheduler"):
        backend_from_args(2, "tcp://h:8786")
    with pytest.raises(StudyError, match="--jobs must be at least 1"):
        backend_from_args(0, None)
    with pytest.raises(StudyError, match="not one of"):
        Backend("threads")


# -- a real scheduler and worker started from the command line (--scheduler) --------------
def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_scheduler_address_runs_the_jobs_on_its_workers(procs, tmp_path):
    """``--scheduler ADDRESS``: a `dask scheduler` and a `dask worker` process, started as a
    user would, run the jobs; the results equal the serial run's, and the Monte Carlo CLI
    gives the same table through the scheduler as serially."""
    import json
    import subprocess
    import sys
    import time
    from distributed import Client
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs.python("-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
                 str(port), "--dashboard-address", "127.0.0.1:0")
    worker = procs.python("-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
                          "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1")
    deadline = time.monotonic() + 60
    while True:                              # until both worker processes have joined
        try:
            with Client(address, timeout="2s") as c:
                if len(c.scheduler_info()["workers"]) == 2:
                    break
        except OSError:
            pass
        assert worker.poll() is None, worker.communicate()
        assert time.monotonic() < deadline, "the workers did not join the scheduler"
        time.sleep(0.5)
    # a worker started on its own imports the job function by name: an installed one (the
    # test module's are not on its path, as a user's scripts would not be)
    import operator
    items = list(range(20))
    assert map_jobs(operator.neg, items, Backend("dask", address=address)) == \
        map_jobs(operator.neg, items, Backend("serial"))

    def mc(*extra: str) -> list:
        out = tmp_path / ("mc" + "_".join(extra).replace("/", "").replace(":", ""))
        p = subprocess.run([sys.executable, "-m", "seatstack.cli", "study", "--monte-carlo",
                            "3", "--distance", "40", "--controllers", "passive,lqr",
                            "--no-figures", "--quiet", "--out", str(out), *extra],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        return json.loads((out / "montecarlo.json").read_text())["scenarios"]

    assert mc("--scheduler", address) == mc("--jobs", "1")


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_error_line():
    import subprocess
    import sys
    address = f"tcp://127.0.0.1:{_free_port()}"      # nothing listens there
    p = subprocess.run([sys.executable, "-m", "seatstack.cli", "study", "--monte-carlo", "2",
                        "--distance", "40", "--scheduler", address, "--out", "/tmp/never"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert lines[-1].startswith(f"ERROR: --scheduler {address}: cannot connect"), p.stderr

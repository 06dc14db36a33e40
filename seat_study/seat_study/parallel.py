"""Run independent jobs serially, on this machine's cores, or on a Dask cluster.

One entry point, :func:`map_jobs`, serves the fleet analysis (``seatstack analyze``) and the
Monte Carlo study (``seatstack study --monte-carlo``). It returns one :class:`JobResult` per
item, in the items' order, whatever order the jobs finish in; so a parallel run gives the
same list as a serial one, provided each job is a pure function of its item.

Backends (:class:`Backend`, from ``--jobs`` and ``--scheduler``):

- ``serial``: a plain loop in this process (the reference; ``--jobs 1``);
- ``local``: a ``dask.distributed`` ``LocalCluster`` of ``workers`` processes, one thread
  each, on this machine (the default, with every core);
- ``dask``: an existing Dask scheduler at ``address`` (``--scheduler tcp://host:8786``).

What a job may do when it fails:

- raise one of :data:`seat_study.errors.USER_ERRORS` (a corrupt bag, a bad parameter): the
  failure is the item's, it is reported in :attr:`JobResult.error` and not retried;
- raise anything else: it is run again, ``retries`` times, where it ran;
- lose its worker (killed, out of memory): the scheduler runs its task again on another
  worker, up to its ``distributed.scheduler.allowed-failures``. Each item's result is
  taken once, from its own future, so a retried job is never counted twice. A job may *run*
  more than once (a dead worker's finished results that were not fetched yet are computed
  again), so a job must return its result, not add it to a shared total or file.

Items go to Dask in tasks of several (``chunk_size``, about 4 tasks per worker by default), so
that short jobs do not pay the scheduler's per-task cost one by one.

Only the item and the job's return value cross the network (pickled); a job that reads
files, such as a bag, is given its path, so every worker must see the same file system.
docs/scaling.md says more.
"""
from __future__ import annotations

import logging
import os
from concurrent.futures import CancelledError
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from .errors import USER_ERRORS, StudyError

__all__ = ["Backend", "JobResult", "backend_from_args", "map_jobs", "add_backend_args"]

KINDS = ("serial", "local", "dask")


@dataclass(frozen=True)
class Backend:
    """Where :func:`map_jobs` runs its jobs.

    kind : ``"serial"``, ``"local"`` or ``"dask"``.
    workers : worker processes of the ``local`` cluster (ignored otherwise).
    address : the Dask scheduler's address for ``dask`` (``tcp://host:8786``).
    """

    kind: str = "serial"
    workers: int = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise StudyError(f"backend {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.kind == "local" and self.workers < 1:
            raise StudyError(f"--jobs must be at least 1, got {self.workers}")
        if self.kind == "dask" and not self.address:
            raise StudyError("--scheduler needs an address, e.g. tcp://10.0.0.5:8786")

    def describe(self) -> str:
        """One line for logs and reports, e.g. ``local (2 worker processes)``."""
        if self.kind == "local":
            return f"local ({self.workers} worker process{'es' if self.workers > 1 else ''})"
        if self.kind == "dask":
            return f"dask ({self.address})"
        return "serial"


@dataclass(frozen=True)
class JobResult:
    """What one job gave: ``value``, or ``error`` (one line naming the failure)."""

    index: int
    name: str
    value: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def add_backend_args(p) -> None:
    """``--jobs N`` and ``--scheduler ADDRESS`` on an argparse parser."""
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes on this machine [every core]; 1: serial, in this "
                        "process")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the jobs on this Dask distributed scheduler, e.g. "
                        "tcp://10.0.0.5:8786 (workers must see the same files; "
                        "docs/scaling.md)")


def backend_from_args(jobs: int | None, scheduler: str | None, n_items: int | None = None
                      ) -> Backend:
    """The backend ``--jobs`` / ``--scheduler`` ask for.

    ``--scheduler`` wins (``--jobs`` with it is refused). Without either: a local cluster
    with every core, or serial when there is at most one core or one item (a cluster's
    start-up, about 2 s, would cost more than it saves).
    """
    if scheduler is not None:
        if jobs is not None:
            raise StudyError("--jobs and --scheduler exclude each other: the cluster's "
                              "workers are the scheduler's")
        return Backend("dask", address=scheduler)
    if jobs is not None and jobs < 1:
        raise StudyError(f"--jobs must be at least 1, got {jobs}")
    workers = jobs if jobs is not None else (os.cpu_count() or 1)
    if n_items is not None:
        workers = min(workers, max(n_items, 1))
    if workers <= 1:
        return Backend("serial")
    return Backend("local", workers=workers)


# -- the job wrapper (runs on the worker) --------------------------------------------------
def _run_one(fn: Callable[[Any], Any], item: Any) -> tuple[str, Any]:
    """Call ``fn(item)``; a user error becomes ``("error", message)``, not a retry."""
    try:
        return "ok", fn(item)
    except USER_ERRORS as exc:
        return "error", str(exc)


def _failure(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def map_jobs(fn: Callable[[Any], Any], items: Sequence[Any], backend: Backend, *,
             names: Sequence[str] | None = None, retries: int = 1,
             progress: Callable[[int, int], None] | None = None,
             client: Any = None, chunk_size: int | None = None) -> list[JobResult]:
    """Run ``fn(item)`` for every item on ``backend``; one :class:`JobResult` per item, in
    order.

    Parameters
    ----------
    fn : a module-level function (Dask pickles it by reference); it must be deterministic
        in its item for parallel and serial runs to agree.
    items : the jobs' inputs (picklable: paths, small dataclasses).
    names : one label per item for errors and progress [``str(item)``].
    retries : extra attempts for a job that raised an unexpected exception.
    progress : called as ``progress(done, total)`` after each job.
    client : an existing ``distributed.Client`` to use instead of making one (tests).
    chunk_size : items per Dask task [about 4 tasks per worker]; 1 for long jobs of uneven
        length (a fleet of long runs), more for many short ones (Monte Carlo scenarios).
    """
    items = list(items)
    names = [str(i) for i in items] if names is None else [str(n) for n in names]
    if len(names) != len(items):
        raise ValueError(f"{len(names)} names for {len(items)} items")
    if not items:
        return []
    if backend.kind == "serial" and client is None:
        return _map_serial(fn, items, names, retries, progress)
    return _map_dask(fn, items, names, backend, retries, progress, client, chunk_size)


def _attempts(fn: Callable[[Any], Any], item: Any, retries: int) -> tuple[str, Any]:
    """``_run_one`` with ``retries`` more attempts after an unexpected exception."""
    for attempt in range(retries + 1):
        try:
            return _run_one(fn, item)
        except Exception as exc:          # noqa: BLE001 - reported per item
            if attempt == retries:
                return "failed", _failure(exc)
    raise AssertionError("unreachable")


def _run_chunk(fn: Callable[[Any], Any], items: list, retries: int) -> list[tuple[str, Any]]:
    """One Dask task: several items, each with its own attempts and outcome."""
    return [_attempts(fn, item, retries) for item in items]


def _map_serial(fn, items, names, retries, progress) -> list[JobResult]:
    out = []
    for i, (item, name) in enumerate(zip(items, names)):
        out.append(_result(i, name, *_attempts(fn, item, retries)))
        if progress is not None:
            progress(i + 1, len(items))
    return out


def _result(i: int, name: str, status: str, value: Any) -> JobResult:
    if status == "ok":
        return JobResult(i, name, value=value)
    return JobResult(i, name, error=str(value))


def _chunk_size(n_items: int, n_workers: int, chunk_size: int | None) -> int:
    """Items per Dask task: given, or about 4 tasks per worker (at least 1 item each), so a
    small job does not pay the scheduler's per-task cost alone and the load still balances."""
    if chunk_size is not None:
        return max(1, int(chunk_size))
    return max(1, n_items // (4 * max(n_workers, 1)))


def _map_dask(fn, items, names, backend, retries, progress, client,
              chunk_size) -> list[JobResult]:
    from distributed import as_completed

    with _client_for(backend, client) as cl:
        workers = sum(cl.nthreads().values()) or backend.workers
        size = _chunk_size(len(items), workers, chunk_size)
        starts = list(range(0, len(items), size))
        stamp = time.time_ns()
        # an unexpected exception is retried inside the task, item by item; Dask itself
        # reruns a task whose worker died
        futures = [cl.submit(_run_chunk, fn, items[a:a + size], retries,
                             key=f"seatstack-jobs-{a}-{stamp}", pure=False)
                   for a in starts]
        first = {f.key: a for f, a in zip(futures, starts)}
        results: list[JobResult | None] = [None] * len(items)
        done = 0
        for fut in as_completed(futures):
            a = first[fut.key]
            n = min(size, len(items) - a)
            if results[a] is not None:      # as_completed yields each future once; be sure
                continue
            # result() waits: a future reported done can be lost again with its worker
            # (a dead worker's results are recomputed), and then finishes later
            try:
                outcomes = fut.result()
            except (Exception, CancelledError) as exc:   # noqa: BLE001 - reported per item
                outcomes = [("failed", _failure(exc))] * n
            for k, (status, value) in enumerate(outcomes):
                results[a + k] = _result(a + k, names[a + k], status, value)
            fut.release()
            done += n
            if progress is not None:
                progress(done, len(items))
    return [r for r in results if r is not None]


class _client_for:
    """A ``distributed.Client`` for the backend, closed (with its local cluster) on exit."""

    def __init__(self, backend: Backend, client: Any) -> None:
        self.backend, self.given = backend, client
        self.client = self.cluster = None

    def __enter__(self):
        if self.given is not None:
            return self.given
        from distributed import Client, LocalCluster
        if self.backend.kind == "local":
            # on this machine only, the scheduler's HTTP server on a free port (two
            # clusters at once must not fight over the dashboard's 8787)
            self.cluster = LocalCluster(n_workers=self.backend.workers, threads_per_worker=1,
                                        processes=True, host="127.0.0.1",
                                        dashboard_address="127.0.0.1:0",
                                        silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(self.backend.address, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise StudyError(f"--scheduler {self.backend.address}: cannot connect "
                                  f"({_failure(exc)}); is `dask scheduler` running there?"
                                  ) from None
        return self.client

    def __exit__(self, *exc) -> None:
        for thing in (self.client, self.cluster):
            if thing is not None:
                try:
                    thing.close()
                except Exception as err:          # noqa: BLE001 - shutting down
                    print(f"warning: closing the Dask {type(thing).__name__}: {err}",
                          file=sys.stderr)

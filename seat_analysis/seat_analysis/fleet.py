"""The fleet analysis: many runs, one summary each, grouped into daily exposures.

:func:`analyze_fleet` finds the runs (:mod:`.fleet_discover`), takes each unchanged run's
summary from the cache (:mod:`.fleet_cache`), runs :func:`.fleet_run.summarize_run` for the
others through :func:`seat_study.parallel.map_jobs` (serial, local cores or a Dask cluster),
groups the runs (:mod:`.fleet_groups`) and returns one JSON-ready dict (``fleet.json``,
schema :data:`SCHEMA`). Only this client writes the cache; the jobs return their summaries.
A run whose job fails (a corrupt bag) is listed in ``failed`` with its one-line error and
left out of the groups; the others are analysed.
"""
from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Callable
from pathlib import Path

from seat_control.comfort.exposure import (ACTION_A8_M_S2, ACTION_VDV_M_S175, LIMIT_A8_M_S2,
                                           LIMIT_VDV_M_S175, REFERENCE_DURATION_S)

from seat_study.parallel import Backend, backend_from_args, map_jobs
from .fleet_cache import FleetCache, code_version, run_key
from .fleet_discover import discover
from .fleet_groups import group_exposure, group_runs, group_value, time_zone
from .fleet_run import FleetOptions, RunJob, summarize_run

__all__ = ["analyze_fleet", "SCHEMA", "comparable"]

#: ``fleet.json`` schema id.
SCHEMA = "seatstack.fleet/1"


def comparable(doc: dict) -> dict:
    """The part of a fleet result that depends only on the runs and the options (not on
    when, where or how it ran, nor on the cache): ``runs``, ``groups``, ``failed``."""
    return {k: doc[k] for k in ("runs", "groups", "failed", "group_by")}


def analyze_fleet(inputs: list[str], *, options: FleetOptions | None = None,
                  group_by: tuple[str, ...] = ("day",), tz: str | None = None,
                  jobs: int | None = None, scheduler: str | None = None,
                  backend: Backend | None = None, cache_path: str | Path | None = None,
                  client=None, job_fn: Callable[[RunJob], dict] = summarize_run,
                  progress: Callable[[int, int], None] | None = None,
                  on_start: Callable[[int, int, Backend | None], None] | None = None
                  ) -> dict:
    """Analyse every run of ``inputs`` (directories, globs, bags); the fleet summary.

    Parameters
    ----------
    inputs : list of str
        Run or bag directories, directories searched recursively, globs.
    options : FleetOptions
        Gravity, fs, remap; ``code_version`` is filled in if empty.
    group_by : tuple of str
        Group keys (:mod:`.fleet_groups`).
    tz : str, optional
        Time zone of the ``day`` key [UTC].
    jobs, scheduler : the ``--jobs`` / ``--scheduler`` options (:func:`backend_from_args`,
        with the number of runs to read); or ``backend`` to fix it.
    cache_path : path, optional
        The cache file; None: no cache.
    client : an existing ``distributed.Client`` (tests).
    job_fn : the per-run job (a module-level function of a :class:`RunJob`).
    progress : ``progress(done, total)`` after each job.
    on_start : ``on_start(n_cached, n_to_read, backend)`` before the jobs start.

    Raises
    ------
    BagError, AnalysisError
        No run found, a bad option (before any bag is read).
    """
    tzinfo = time_zone(tz)
    if backend is None:
        backend_from_args(jobs, scheduler)            # bad --jobs / --scheduler: refuse now
    opts = options or FleetOptions()
    if not opts.code_version:
        opts = FleetOptions(opts.gravity_m_s2, opts.fs_hz, tuple(sorted(opts.remap)),
                            code_version())
    refs = discover(inputs)
    cache = FleetCache(cache_path)
    keys: list[str | None] = []
    summaries: list[dict | None] = []
    for r in refs:
        try:
            k = run_key(r.path, opts)
        except OSError:
            k = None                      # the job will fail on it, with the reason
        keys.append(k)
        summaries.append(cache.get(k) if k is not None else None)
    todo = [i for i, s in enumerate(summaries) if s is None]
    be = backend or backend_from_args(jobs, scheduler, n_items=len(todo))
    if on_start is not None:
        on_start(len(refs) - len(todo), len(todo), be if todo else None)
    results = map_jobs(job_fn, [RunJob(str(refs[i].path), opts) for i in todo], be,
                       names=[refs[i].name for i in todo], progress=progress, client=client)
    failed = []
    for i, res in zip(todo, results):
        if res.ok:
            summaries[i] = res.value
            if keys[i] is not None:
                cache.put(keys[i], refs[i].name, res.value)
        else:
            failed.append({"run": refs[i].name, "path": str(refs[i].path),
                           "error": res.error})
    cache_file = cache.save()

    ok = [(refs[i], s) for i, s in enumerate(summaries) if s is not None]
    runs = []
    for r, s in ok:
        row = {"run": r.name, "path": str(r.path),
               "group": {k: group_value(k, r.path, r.name, s, tzinfo) for k in group_by},
               "partial_a8_m_s2": s["aw_rms"] * math.sqrt(s["duration_s"] /
                                                          REFERENCE_DURATION_S)}
        row.update(s)
        runs.append(row)
    grouped = group_runs([(r.path, r.name, s) for r, s in ok], group_by, tzinfo)
    groups = [{"key": dict(zip(group_by, g)), **group_exposure(members, tzinfo)}
              for g, members in grouped.items()]
    total_s = sum(s["duration_s"] for _r, s in ok)
    return {
        "schema": SCHEMA,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "inputs": list(inputs),
        "group_by": list(group_by),
        "method": {
            "gravity_removed_m_s2": opts.gravity_m_s2, "fs_hz": opts.fs_hz,
            "remap": dict(opts.remap), "code_version": opts.code_version,
            "time_zone": tz or "UTC",
            "exposure": "run i: a_w RMS a_wi over T_i = n_samples / fs and its VDV_i; group: "
                        "A(8) = sqrt(sum a_wi^2 T_i / T0), T0 = 28800 s (Directive "
                        "2002/44/EC Annex B, SI 2005/1093 Sch. 2); daily VDV = "
                        "(sum VDV_i^4)^(1/4) (ISO 2631-1:1997 6.3.2); reached: >=",
            "a8_action_m_s2": ACTION_A8_M_S2, "a8_limit_m_s2": LIMIT_A8_M_S2,
            "vdv_action_m_s175": ACTION_VDV_M_S175, "vdv_limit_m_s175": LIMIT_VDV_M_S175,
        },
        "backend": be.describe() if todo else "none (every run from the cache)",
        "counts": {"found": len(refs), "analysed": len(ok), "cached": len(refs) - len(todo),
                   "read": len(todo), "failed": len(failed)},
        "cache": None if cache_file is None else str(cache_file),
        "cache_note": cache.note,
        "drive_s": total_s,
        "read_drive_s": sum(summaries[i]["duration_s"] for i in todo
                            if summaries[i] is not None),
        "runs": runs,
        "failed": failed,
        "groups": groups,
    }

"""Run a Monte Carlo study: draw in the client, one job per scenario on the backend, and
put the results back beside their draws.

:func:`run_monte_carlo` draws every scenario first (:func:`.montecarlo.draw_scenarios`),
then maps :func:`.montecarlo_job.run_job` over them with :func:`seat_study.parallel.map_jobs`
(serial, a local cluster or a Dask scheduler). Each scenario's result is taken once, from
its own job, in the draw's order: the same seed gives the same :class:`McResult` rows on
every backend.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from seat_control.comfort.metrics import TAU_S

from .errors import StudyError
from .parallel import Backend, JobResult, map_jobs
from .montecarlo import DEFAULT_RANGES, McDraw, McRanges, draw_scenarios
from .montecarlo_job import DEFAULT_MC_CONTROLLERS, McJob, parse_mc_controllers, run_job

__all__ = ["McResult", "run_monte_carlo", "check_length"]


@dataclass
class McResult:
    """A Monte Carlo run: its settings, the draws and one job result per draw.

    ``rows`` holds one dict per scenario that ran: the drawn values
    (:meth:`McDraw.as_dict`) and ``results`` {controller: metrics}; ``failures`` the
    (scenario, error) of any that did not.
    """

    seed: int
    ranges: McRanges
    controllers: tuple[str, ...]
    distance_m: float | None
    duration_s: float | None
    backend: str
    draws: list[McDraw]
    jobs: list[JobResult] = field(default_factory=list)

    @property
    def rows(self) -> list[dict]:
        out = []
        for draw, job in zip(self.draws, self.jobs):
            if job.ok:
                if job.value["index"] != draw.index:       # map_jobs keeps the order
                    raise RuntimeError(f"job {job.index} returned scenario "
                                       f"{job.value['index']}, expected {draw.index}")
                out.append({**draw.as_dict(), "results": job.value["results"]})
        return out

    @property
    def failures(self) -> list[tuple[str, str]]:
        return [(j.name, j.error) for j in self.jobs if not j.ok]

    def config(self) -> dict:
        """The settings, JSON-ready."""
        return {"n": len(self.draws), "seed": self.seed, "controllers": list(self.controllers),
                "distance_m": self.distance_m, "duration_s": self.duration_s,
                "ranges": self.ranges.as_dict(), "design": "Table 1 (nominal)",
                "backend": self.backend}


def check_length(distance_m: float | None, duration_s: float | None,
                 ranges: McRanges = DEFAULT_RANGES) -> None:
    """A one-line StudyError unless every drive lasts at least one ISO 2631-1 running-RMS
    window (1 s): ``duration_s`` [s], or ``distance_m`` [m] at the fastest speed of
    ``ranges``."""
    for option, v, unit in (("--distance", distance_m, "m"), ("--duration", duration_s, "s")):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise StudyError(f"{option} must be > 0 {unit}, got {v!r}")
    if distance_m is None and duration_s is None:
        raise StudyError("give --distance or --duration")
    if duration_s is not None:
        if duration_s < TAU_S:
            raise StudyError(f"--duration must be at least {TAU_S:g} s (one ISO 2631-1 "
                                 f"running-RMS window), got {duration_s:g}")
        return
    v_kmh = ranges.max_speed_kmh()
    if distance_m / (v_kmh / 3.6) < TAU_S:
        raise StudyError(f"--distance {distance_m:g} m lasts "
                             f"{distance_m / (v_kmh / 3.6):.2f} s at {v_kmh:g} km/h, the "
                             f"fastest speed drawn; a drive needs at least {TAU_S:g} s (one "
                             f"ISO 2631-1 running-RMS window): give at least "
                             f"{math.ceil(TAU_S * v_kmh / 3.6)} m")


def run_monte_carlo(n: int, seed: int = 0, *, ranges: McRanges = DEFAULT_RANGES,
                    controllers: Sequence[str] = DEFAULT_MC_CONTROLLERS,
                    distance_m: float | None = 250.0, duration_s: float | None = None,
                    backend: Backend = Backend("serial"),
                    progress: Callable[[int, int], None] | None = None, client: Any = None,
                    job_fn: Callable[[McJob], dict] = run_job, retries: int = 1) -> McResult:
    """Draw ``n`` scenarios from ``seed`` and drive each under every one of ``controllers``.

    Parameters
    ----------
    n, seed, ranges : what to draw (:func:`.montecarlo.draw_scenarios`).
    controllers : names (:data:`.montecarlo_job.MC_CONTROLLERS`).
    distance_m : each drive's road length [m]; ``duration_s`` [s] wins when given.
    backend, client, retries, progress : as :func:`seat_study.parallel.map_jobs`.
    job_fn : what each job runs [:func:`.montecarlo_job.run_job`]; a module-level function
        of an :class:`McJob` (tests wrap it).
    """
    ctrls = parse_mc_controllers(",".join(controllers))
    check_length(distance_m, duration_s, ranges)
    draws = draw_scenarios(n, seed, ranges)
    jobs = [McJob(d, ctrls, None if duration_s is not None else float(distance_m),
                  None if duration_s is None else float(duration_s)) for d in draws]
    results = map_jobs(job_fn, jobs, backend, names=[d.name for d in draws], retries=retries,
                       progress=progress, client=client)
    return McResult(seed=int(seed), ranges=ranges, controllers=ctrls,
                    distance_m=jobs[0].distance_m, duration_s=jobs[0].duration_s,
                    backend=backend.describe(), draws=draws, jobs=results)

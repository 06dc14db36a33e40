"""One job of ``seatstack study --monte-carlo``: one drawn scenario under every chosen
controller, on a worker (or in this process).

A job is one :class:`McJob`: the scenario and the controllers. It drives the scenario once
per controller through the offline engine (:func:`seat_study.engine.run_scenario`, the one
implementation the study and the nodes use; the ``lqg`` through
:func:`seat_study.estimation.lqg_drive`, as ``study --compare``). Within a job the road
is synthesised once and the drawn plant discretised once (the engine's caches), and shared
by its controllers; the designs are the nominal plant's, made once per worker process.

:func:`run_job` is a pure function of its job: it returns a small dict (the drawn values and
one row of :data:`METRIC_KEYS` per controller) and writes nothing, so a job that runs twice
(a worker lost) is still counted once.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from seat_control.comfort.metrics import evaluate
from seat_control.controllers import CONTROLLERS
from seat_sim.params import TABLE1
from seat_sim.tyre import total_tyre_force_n

from .engine import Scenario, road_samples, run_scenario
from .controller_list import parse_controller_list
from .montecarlo import McDraw

__all__ = ["McJob", "run_job", "scenario_for", "METRIC_KEYS", "MC_CONTROLLERS",
           "DEFAULT_MC_CONTROLLERS", "STROKE_LIMIT_M", "parse_mc_controllers"]

#: Controllers a Monte Carlo run accepts: every one of the table (``lqg`` with its filter).
MC_CONTROLLERS = CONTROLLERS
#: The default: the paper's LQR and the baselines of docs/controllers.md. The MPC (a QP
#: per 5 ms step, stepped in Python) and the LQG (a Kalman design per drawn speed) cost more
#: per drive: ask for them.
DEFAULT_MC_CONTROLLERS = ("passive", "skyhook", "pid", "lqr")
#: The seat's end stop [m]: the stroke guard's limit, and where a hit is counted.
STROKE_LIMIT_M = 0.05
#: |u| at or above this counts as saturated.
_SATURATED = 1.0 - 1e-9
#: One controller's figures in one scenario.
METRIC_KEYS = ("aw_rms", "vdv_m_s175", "mtvv", "crest_factor", "peak_stroke_m",
               "end_stop_hits", "u_max_abs", "saturated_share", "tyre_force_min_n")


@dataclass(frozen=True)
class McJob:
    """What one job gets: the drawn scenario, the controllers, and the drive's length
    (``distance_m`` [m], or ``duration_s`` [s] when given)."""

    draw: McDraw
    controllers: tuple[str, ...]
    distance_m: float | None = 250.0
    duration_s: float | None = None


def parse_mc_controllers(text: str) -> tuple[str, ...]:
    """``"passive,lqr"`` -> a tuple; a one-line StudyError names an unknown or repeated
    one."""
    return parse_controller_list(text, "--controllers", MC_CONTROLLERS,
                                 DEFAULT_MC_CONTROLLERS, unique=True)


def scenario_for(draw: McDraw, controller: str, distance_m: float | None = 250.0,
                 duration_s: float | None = None) -> Scenario:
    """The engine's :class:`Scenario` of ``draw`` under ``controller``: the drawn plant,
    the design on Table 1 (as the study's wear and mass sweeps)."""
    return Scenario(road_class=draw.road_class, speed_kmh=draw.speed_kmh,
                    distance_m=None if duration_s is not None else distance_m,
                    duration_s=duration_s, seed=draw.road_seed,
                    controller="passive" if controller == "lqg" else controller,
                    plant=draw.plant(), design=TABLE1, stroke_limit_m=STROKE_LIMIT_M)


def _metrics(x, u, m, tyre_n) -> dict:
    """The row of :data:`METRIC_KEYS` from the states x (n, 7), the command u (n,), the
    ISO 2631-1 metrics ``m`` of the seat's acceleration and the tyre load (n,) [N]."""
    stroke = x[:, 0] - x[:, 2]
    beyond = np.abs(stroke) >= STROKE_LIMIT_M
    hits = int(np.count_nonzero(beyond[1:] & ~beyond[:-1]) + (1 if beyond[0] else 0))
    return {"aw_rms": float(m.aw_rms), "vdv_m_s175": float(m.vdv), "mtvv": float(m.mtvv),
            "crest_factor": float(m.crest_factor),
            "peak_stroke_m": float(np.max(np.abs(stroke))), "end_stop_hits": hits,
            "u_max_abs": float(np.max(np.abs(u))),
            "saturated_share": float(np.mean(np.abs(u) >= _SATURATED)),
            "tyre_force_min_n": float(np.min(tyre_n))}


def drive(sc: Scenario, controller: str) -> dict:
    """One row of :data:`METRIC_KEYS`: scenario ``sc`` under ``controller``."""
    if controller != "lqg":
        r = run_scenario(sc)
        t = r.trajectory
        return _metrics(t.x, t.u, r.metrics, r.tyre_force_n)
    from .estimation import lqg_drive
    zeta = road_samples(sc)
    tr = lqg_drive(sc, zeta)
    return _metrics(tr.x, tr.u, evaluate(tr.accel, 1.0 / sc.dt_s),
                    total_tyre_force_n(tr.x, zeta, sc.plant))


def run_job(job: McJob) -> dict:
    """Drive ``job.draw`` under each of ``job.controllers``; ``{"index", "scenario",
    "results": {controller: {METRIC_KEYS...}}}`` (the draw itself stays with the client)."""
    results = {c: drive(scenario_for(job.draw, c, job.distance_m, job.duration_s), c)
               for c in job.controllers}
    return {"index": job.draw.index, "scenario": job.draw.name, "results": results}

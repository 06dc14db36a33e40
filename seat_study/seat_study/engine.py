"""Offline engine: one drive (road class, speed, controller, seed) through the same core the
nodes use — road synthesis, the ZOH plant, the saturated feedback law and ISO 2631-1.

No ROS here. The study, ``seatstack run`` (for its side-by-side check) and the integration
tests all call :func:`run_scenario`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from road_profile.errors import RoadError
from road_profile.synthesis import RoadSpec, SyntheticRoad
from road_profile.timebase import n_samples_for, road_time_series
from seat_control.closed_loop import Trajectory, simulate
from seat_control.comfort.metrics import ComfortMetrics, evaluate
from seat_control.controllers import (DEFAULT_SKYHOOK_C, STEPWISE_CONTROLLERS, StateFeedback,
                                      level_for, make_controller)
from seat_control.lqr import PAPER_WEIGHTS, BrysonWeights
from seat_sim.discrete import discretize
from seat_sim.model import FA, Z1, Z1D, equilibrium_state
from seat_sim.params import TABLE1, BusSeatParams
from seat_sim.tyre import time_off_road, total_tyre_force_n

__all__ = ["Scenario", "RunResult", "run_scenario", "controller_for", "road_samples",
           "PAPER_SCENARIOS", "RESULT_KEYS"]

#: The paper's 14 (road class, speed km/h) scenarios (section 3).
PAPER_SCENARIOS = (
    [("A", v) for v in (40, 60, 80, 100, 120)]
    + [("B", v) for v in (40, 60, 80, 100)]
    + [("C", v) for v in (40, 60, 80)]
    + [("D", v) for v in (40, 60)]
)

#: Keys of one run in results.json.
RESULT_KEYS = ("road_class", "speed_kmh", "suspension", "controller", "seed", "distance_m",
               "aw_rms", "z1_rms", "z1dot_rms", "u_max_abs", "fa_max_abs", "tyre_force_min",
               "tyre_off_road_s", "tyre_off_road_fraction", "comfort")


@dataclass(frozen=True)
class Scenario:
    """One drive.

    road_class : ISO 8608 class name (paper's "A".."D" or "ISO-A".."ISO-H");
    speed_kmh : bus speed [km/h]; distance_m : road length driven [m] (or ``duration_s``);
    seed : road phase seed; controller : name (see seat_control.controllers.CONTROLLERS);
    plant : parameters of the simulated plant; design : parameters the controller is designed
    on (default: same as plant; the robustness sweeps keep the nominal design);
    dt_s : step [s] (1 kHz, as the nodes); level_corner_hz : corner of the controller's
    road-level reference [Hz] (None = the default, 0 = off: absolute heights; always off for
    ``lqr-paper``; seat_control.level).
    """

    road_class: str = "B"
    speed_kmh: float = 100.0
    distance_m: float | None = 250.0
    duration_s: float | None = None
    seed: int = 0
    controller: str = "lqr"
    plant: BusSeatParams = TABLE1
    design: BusSeatParams | None = None
    weights: BrysonWeights = PAPER_WEIGHTS
    K: tuple[float, ...] | None = None
    skyhook_c: float = DEFAULT_SKYHOOK_C
    stroke_limit_m: float = 0.05      # seat end stop for the stroke guard (0 = off)
    dt_s: float = 1e-3
    road: RoadSpec | None = None  # full road spec override (band, harmonics)
    road_events: tuple = ()       # road_profile.events objects or specs, added on top
    level_corner_hz: float | None = None

    @property
    def suspension(self) -> str:
        return "passive" if self.controller == "passive" else "active"

    def road_spec(self) -> RoadSpec:
        spec = self.road if self.road is not None else RoadSpec(road_class=self.road_class,
                                                                seed=self.seed)
        if self.road_events:
            spec = replace(spec, events=spec.events + tuple(self.road_events))
        return spec

    def n_samples(self) -> int:
        return n_samples_for(distance_m=self.distance_m, duration_s=self.duration_s,
                             speed_kmh=self.speed_kmh, dt_s=self.dt_s)


@dataclass
class RunResult:
    """Outcome of :func:`run_scenario`: the trajectory, the ISO 2631 metrics and a summary."""

    scenario: Scenario
    trajectory: Trajectory
    metrics: ComfortMetrics
    tyre_force_n: np.ndarray
    summary: dict = field(default_factory=dict)

    @property
    def distance_m(self) -> np.ndarray:
        """Distance travelled at each sample [m], (n,)."""
        n = self.trajectory.u.shape[0]
        return np.arange(n) * self.trajectory.dt_s * self.scenario.speed_kmh / 3.6


def controller_for(sc: Scenario):
    """The control law of scenario ``sc`` (designed on ``sc.design`` or ``sc.plant``): a
    :class:`StateFeedback`, or a fresh law object for the MPC and the PID (they keep an
    inner state and counters, so no two drives share one)."""
    level = level_for(sc.controller, sc.level_corner_hz, float(sc.dt_s))
    if sc.K is None and sc.controller in STEPWISE_CONTROLLERS:
        law = _stepwise(sc.controller, sc.design or sc.plant, sc.weights, float(sc.dt_s),
                        level)
        law.stroke_limit_m = float(sc.stroke_limit_m)
        return law
    law = _controller(sc.controller, sc.design or sc.plant, sc.weights, sc.K, sc.skyhook_c)
    # a fresh object (its level filter's state is its own), with the scenario's guard and level
    return replace(law, stroke_limit_m=float(sc.stroke_limit_m), level=level)


def _stepwise(name: str, params: BusSeatParams, weights: BrysonWeights, dt_s: float, level):
    if name == "mpc":
        from seat_control.mpc import MpcLaw
        return MpcLaw(_mpc_design(params, weights), level=level)
    from seat_control.pid import make_pid      # its states step at the scenario's dt_s
    return make_pid(params, dt_s=dt_s, level=level)


@lru_cache(maxsize=16)
def _mpc_design(params: BusSeatParams, weights: BrysonWeights):
    from seat_control.mpc import design_mpc
    return design_mpc(params, weights)


@lru_cache(maxsize=64)
def _controller(name, params, weights, K, skyhook_c) -> StateFeedback:
    return make_controller(name, params, weights, None if K is None else np.array(K), skyhook_c)


@lru_cache(maxsize=32)
def _road_cached(spec: RoadSpec, speed_kmh: float, dt_s: float, n: int) -> np.ndarray:
    z = road_time_series(SyntheticRoad(spec), speed_kmh, dt_s, n)
    z.setflags(write=False)
    return z


def road_samples(sc: Scenario) -> np.ndarray:
    """Road elevation under the tyre at t_k = k dt [m], (n,), exactly as the road node sends."""
    return _road_cached(sc.road_spec(), float(sc.speed_kmh), float(sc.dt_s), sc.n_samples())


@lru_cache(maxsize=16)
def _model(params: BusSeatParams, dt_s: float):
    return discretize(params, dt_s)


def run_scenario(sc: Scenario, zeta_m: np.ndarray | None = None) -> RunResult:
    """Simulate scenario ``sc`` and evaluate it. ``zeta_m`` overrides the synthetic road."""
    if not (isinstance(sc.speed_kmh, (int, float)) and math.isfinite(sc.speed_kmh)
            and sc.speed_kmh > 0):
        raise RoadError(f"speed_kmh must be a finite number > 0 km/h, got {sc.speed_kmh!r}")
    zeta = road_samples(sc) if zeta_m is None else np.asarray(zeta_m, dtype=float)
    model = _model(sc.plant, float(sc.dt_s))
    law = controller_for(sc)
    traj = simulate(model, law, zeta, x0=equilibrium_state(zeta[0]))
    fs = 1.0 / sc.dt_s
    metrics = evaluate(traj.accel, fs)
    tyre = total_tyre_force_n(traj.x, zeta, sc.plant)
    off_s, off_share = time_off_road(tyre, sc.dt_s)
    x = traj.x
    summary = {
        "road_class": sc.road_class,
        "speed_kmh": float(sc.speed_kmh),
        "suspension": sc.suspension,
        "controller": sc.controller,
        "seed": int(sc.seed),
        "distance_m": float(len(zeta) * sc.dt_s * sc.speed_kmh / 3.6),
        "aw_rms": float(metrics.aw_rms),
        "z1_rms": float(np.sqrt(np.mean(x[:, Z1] ** 2))),
        "z1dot_rms": float(np.sqrt(np.mean(x[:, Z1D] ** 2))),
        "u_max_abs": float(np.max(np.abs(traj.u))),
        "fa_max_abs": float(np.max(np.abs(x[:, FA]))),
        "tyre_force_min": float(np.min(tyre)),
        "tyre_off_road_s": off_s,             # total tyre force <= 0 (seat_sim.tyre)
        "tyre_off_road_fraction": off_share,
        "comfort": list(metrics.comfort),
    }
    return RunResult(sc, traj, metrics, tyre, summary)


def with_(sc: Scenario, **kw) -> Scenario:
    """A copy of ``sc`` with fields changed."""
    return replace(sc, **kw)


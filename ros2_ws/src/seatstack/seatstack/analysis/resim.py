"""Re-simulate a recorded drive from the plant's own record, and compare with its states.

The simulator integrates ``x[k+1] = Ad x[k] + Bd u[k] + Hd zeta[k]`` exactly. Given the road
it received (``/road/profile`` in the bag) and the command it says it applied at every step
(``/seat/applied``), the offline kernel must reproduce every recorded state to round-off,
whatever the scheduling was: missed deadlines change *which* u was applied, never the
physics. :func:`resimulate` does that and reports the worst error.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seat_sim.discrete import discretize
from seat_sim.interfaces import APPLIED_FRESH, APPLIED_REASONS
from seat_sim.kernels import open_loop
from seat_sim.model import equilibrium_state
from seat_sim.params import BusSeatParams

from ..bag.reader import BagReader
from ..errors import BagError
from .extract import RunData, find_bag_dir

__all__ = ["Resimulation", "resimulate", "road_from_bag", "plant_from_run", "applied_counts"]


@dataclass(frozen=True)
class Resimulation:
    """Outcome of :func:`resimulate`.

    steps : steps compared; max_rel_error : worst |x_rec - x_sim| over all steps and states,
    each state scaled by its largest recorded magnitude [-]; x_sim : (steps + 1, 7) states.
    """

    steps: int
    max_rel_error: float
    x_sim: np.ndarray


def road_from_bag(bag_dir: str | Path, topic: str = "/road/profile",
                  dt_ns: int = 1_000_000) -> np.ndarray:
    """Road elevation per plant sample k [m], (n,), from the recorded road chunks.

    Raises BagError when the road has no samples or a gap (the plant then held its last
    sample, which this record cannot show).
    """
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory
    ks, zs = [], []
    for m in BagReader(find_bag_dir(bag_dir)).messages([topic]):
        msg = deserialize_message(m.data, JointTrajectory)
        for p in msg.points:
            d = p.time_from_start
            ks.append((d.sec * 1_000_000_000 + d.nanosec) // dt_ns)
            zs.append(p.positions[0] if p.positions else np.nan)
    if not ks:
        raise BagError(f"bag {str(bag_dir)!r} holds no road samples on {topic}")
    ks = np.asarray(ks, dtype=np.int64)
    zs = np.asarray(zs, dtype=float)
    order = np.argsort(ks, kind="stable")
    ks, zs = ks[order], zs[order]
    if ks[0] != 0 or np.any(np.diff(ks) != 1):
        raise BagError(f"bag {str(bag_dir)!r}: the road on {topic} has gaps or duplicates")
    return zs


def plant_from_run(run_dir: str | Path, node: str = "seat_sim") -> BusSeatParams:
    """The plant parameters a run's simulator loaded (``<run>/params.yaml``)."""
    import yaml
    p = Path(run_dir) / "params.yaml"
    if not p.exists():
        return BusSeatParams()
    params = yaml.safe_load(p.read_text()).get(node, {}).get("ros__parameters", {})
    return BusSeatParams(**{k: v for k, v in params.items()
                            if k in BusSeatParams.__dataclass_fields__})


def resimulate(run: RunData, zeta_m: np.ndarray, plant: BusSeatParams,
               dt_s: float = 1e-3) -> Resimulation:
    """Replay the applied commands of ``run`` on the plant and compare with its states.

    The recorded states must be the uninterrupted sequence k = 0 .. n and the applied record
    must cover steps 0 .. n - 1 (BagError otherwise: the record is incomplete).
    """
    dt_ns = int(round(dt_s * 1e9))
    st = run.state_stamp_ns
    if len(st) < 2:
        raise BagError("the run holds fewer than two states: nothing to re-simulate")
    ks = (st - st[0]) // dt_ns
    if np.any(np.diff(ks) != 1):
        raise BagError("the recorded states are not consecutive samples")
    n = len(st) - 1
    ap = run.applied_stamp_ns
    if len(ap) < n:
        raise BagError(f"the applied-command record holds {len(ap)} steps, the run {n}")
    ka = (ap - st[0]) // dt_ns
    if not np.array_equal(ka[:n], np.arange(n)):
        raise BagError("the applied-command record does not match the states step by step")
    if len(zeta_m) < n:
        raise BagError(f"the road holds {len(zeta_m)} samples, the run {n} steps")
    model = discretize(plant, dt_s)
    X = np.empty((n + 1, 7))
    u = np.ascontiguousarray(run.applied_u[:n], dtype=float)
    zeta = np.ascontiguousarray(zeta_m[:n], dtype=float)
    open_loop(model.Ad, model.Bd, model.Hd, equilibrium_state(zeta[0]), u, zeta, X)
    scale = np.maximum(np.max(np.abs(run.x), axis=0), 1e-300)
    err = float(np.max(np.abs(run.x - X) / scale))
    return Resimulation(n, err, X)


def applied_counts(run: RunData) -> dict[str, int]:
    """Steps per reason of the applied record (``fresh``, ``held``, ...) and
    ``longest_non_fresh``: the longest run of consecutive steps that were not fresh."""
    why = run.applied_why
    out = {name: int(np.sum(why == code)) for code, name in APPLIED_REASONS.items()}
    out["steps"] = int(len(why))
    bad = why != APPLIED_FRESH
    longest = 0
    if bad.any():
        edges = np.diff(np.concatenate(([0], bad.astype(np.int8), [0])))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        longest = int(np.max(ends - starts))
    out["longest_non_fresh"] = longest
    return out

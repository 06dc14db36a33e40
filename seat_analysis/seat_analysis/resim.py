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
from seat_common.interfaces import APPLIED_FRESH, APPLIED_REASONS
from seat_sim.kernels import open_loop
from seat_sim.model import equilibrium_state
from seat_sim.params import BusSeatParams

from seat_common.bag.reader import BagReader
from seat_common.cdr import CdrError, RoadChunkReader
from seat_common.errors import BagError
from .extract import RunData, find_bag_dir

__all__ = ["Resimulation", "resimulate", "road_from_bag", "plant_from_run", "applied_counts"]


@dataclass(frozen=True)
class Resimulation:
    """Outcome of :func:`resimulate`.

    steps : steps compared; steps_total : steps of the drive (``steps < steps_total`` when
    the recorder lost samples: each stretch of consecutive states with their applied
    commands is then replayed from its first recorded state); segments : such stretches;
    max_rel_error : worst |x_rec - x_sim| over all compared steps and states, each state
    scaled by its largest recorded magnitude [-].
    """

    steps: int
    steps_total: int
    segments: int
    max_rel_error: float

    @property
    def coverage(self) -> float:
        """Share of the drive's steps that were re-simulated [-]."""
        return self.steps / max(1, self.steps_total)


def road_from_bag(bag_dir: str | Path, topic: str = "/road/profile",
                  dt_ns: int = 1_000_000) -> np.ndarray:
    """Road elevation per plant sample k [m], (n,), from the recorded road chunks.

    Raises BagError when the road has no samples or a gap (the plant then held its last
    sample, which this record cannot show).
    """
    reader = RoadChunkReader()
    ks, zs = [], []
    for m in BagReader(find_bag_dir(bag_dir)).messages([topic]):
        try:
            t_ns, z, _has = reader.read(m.data)
        except CdrError as exc:
            raise BagError(f"bag {str(bag_dir)!r}: a message on {topic} is not a road chunk "
                           f"({exc})") from None
        ks.extend((t_ns // dt_ns).tolist())
        zs.extend(z.tolist())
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

    Step k is checked when the bag holds states k and k + 1 and the applied command of k;
    each stretch of such steps starts from its recorded first state (the drive's start is
    additionally checked against the equilibrium the plant starts in). Raises BagError when
    nothing can be compared.
    """
    dt_ns = int(round(dt_s * 1e9))
    st = run.state_stamp_ns
    if len(st) < 2 or len(run.applied_stamp_ns) < 1:
        raise BagError("the run holds fewer than two states or no applied-command record "
                       "(/seat/applied): nothing to re-simulate")
    t0 = int(st[0])
    ks = (st - t0) // dt_ns
    n_total = int(ks[-1])
    have_x = np.full(n_total + 1, -1, dtype=np.int64)
    have_x[ks] = np.arange(len(ks))
    ka = (run.applied_stamp_ns - t0) // dt_ns
    keep = (ka >= 0) & (ka < n_total)
    u = np.full(n_total, np.nan)
    u[ka[keep]] = run.applied_u[keep]
    ok = (have_x[:-1] >= 0) & (have_x[1:] >= 0) & np.isfinite(u)
    ok &= np.arange(n_total) < len(zeta_m)
    if not ok.any():
        raise BagError("no step has both of its states and its applied command in the bag")
    model = discretize(plant, dt_s)
    edges = np.diff(np.concatenate(([0], ok.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    worst = 0.0
    scale = np.maximum(np.max(np.abs(run.x), axis=0), 1e-300)
    zeta = np.ascontiguousarray(zeta_m, dtype=float)
    for a, b in zip(starts, ends):             # steps a .. b-1, states a .. b
        x0 = equilibrium_state(zeta[0]) if a == 0 else run.x[have_x[a]]
        X = np.empty((b - a + 1, 7))
        open_loop(model.Ad, model.Bd, model.Hd, np.ascontiguousarray(x0),
                  np.ascontiguousarray(u[a:b]), zeta[a:b], X)
        rec = run.x[have_x[a:b + 1]]
        worst = max(worst, float(np.max(np.abs(rec - X) / scale)))
    return Resimulation(int(ok.sum()), n_total, len(starts), worst)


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

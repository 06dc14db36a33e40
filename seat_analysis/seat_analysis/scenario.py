"""What a recorded drive was: road class, speed, controller, seed, from the run's files.

``seatstack run`` writes ``params.yaml`` beside the ``graph/`` bag; the road node also puts its
class, seed and speed on /diagnostics. Either is used; a bag from elsewhere has neither, and its
scenario fields are ``None``.
"""
from __future__ import annotations

from pathlib import Path

import yaml

from .extract import RunData

__all__ = ["scenario", "run_dir_of"]


def run_dir_of(bag_dir: Path) -> Path | None:
    """The ``seatstack run`` directory holding ``bag_dir`` (``<run>/graph``), if it is one."""
    parent = Path(bag_dir).parent
    return parent if (parent / "params.yaml").is_file() else None


def _float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def scenario(d: RunData) -> dict:
    """``{"road_class", "speed_kmh", "controller", "seed", "source"}`` (None where unknown)."""
    out = {"road_class": None, "speed_kmh": None, "controller": None, "seed": None,
           "source": None}
    run = run_dir_of(d.path)
    if run is not None:
        try:
            params = yaml.safe_load((run / "params.yaml").read_text()) or {}
        except (OSError, yaml.YAMLError):
            params = {}
        road = (params.get("road_profile") or {}).get("ros__parameters") or {}
        ctrl = (params.get("lqr_controller") or {}).get("ros__parameters") or {}
        out.update(road_class=road.get("road_class") or (road.get("road_csv") or None),
                   speed_kmh=_float(road.get("speed_kmh")), seed=road.get("seed"),
                   controller=ctrl.get("controller"), source=str(run / "params.yaml"))
    diag = d.last_diagnostic("road_profile")
    if diag is not None:
        v = diag["values"]
        if out["road_class"] is None:
            out["road_class"] = v.get("road_class") or None
        if out["speed_kmh"] is None:
            out["speed_kmh"] = _float(v.get("speed_kmh"))
        if out["seed"] is None and v.get("seed") not in (None, ""):
            out["seed"] = int(_float(v["seed"]) or 0)
        out["source"] = out["source"] or "/diagnostics (road_profile)"
    return out

"""Group the runs of a fleet, and each group's daily exposure (A(8), daily VDV).

Group keys (``--group-by KEY[,KEY...]``, default ``day``):

=============  ===============================================================================
``day``        date of the run's start, ``YYYY-MM-DD``: its first accelerometer sample's log
               time (the recorder's clock) in the ``--tz`` time zone (default UTC)
``dir``        the directory that holds the run, as found (e.g. ``fleet/seat12/2026-12-21``)
``namespace``  the ROS namespace of the run's accelerometer topic (``/`` for the root)
``controller`` the controller (``params.yaml``: lqr_controller.controller)
``road``       the road class or road CSV (``params.yaml``, else the road's /diagnostics)
``speed``      the speed [km/h] (same sources)
``seed``       the road seed (same sources)
``run``        the run itself (one group per run)
any other      a *tag*, e.g. ``seat``, ``driver``, ``vehicle``, ``route``: the bag's
               ``metadata.yaml`` ``custom_data`` entry of that name (rosbag2's field for
               user metadata), else the last directory of the run's path named
               ``KEY=VALUE`` (``fleet/seat=12/driver=anna/run3``)
=============  ===============================================================================

A run without a value for a key goes to the group ``(none)`` of that key; no run is left
out. A(8) is a *daily* exposure: group by ``day`` (with the worker's key, ``seat`` or
``driver``) unless the runs are one day's; a group spanning several days, or more than 24 h
of exposure, is flagged in its notes.

Each group's runs are its partial exposures: run *i* contributes its ``aw_rms`` a_wi
[m/s^2] over its ``duration_s`` T_i [s] and its ``vdv`` VDV_i [m/s^1.75]; the daily figures
are those of :func:`seat_control.comfort.exposure.daily_exposure`:
A(8) = sqrt(sum a_wi^2 T_i / T0), T0 = 28 800 s (Directive 2002/44/EC Annex B; SI 2005/1093
Schedule 2), and VDV = (sum VDV_i^4)^(1/4) (ISO 2631-1:1997 6.3.2), with the action and limit
values reached (>=) or not and the exposure time at which each would be reached.
"""
from __future__ import annotations

import datetime as _dt
import math
import re
from pathlib import Path

from seat_control.comfort.exposure import PartialExposure, daily_exposure

from .errors import AnalysisError

__all__ = ["BUILTIN_KEYS", "NONE", "parse_group_by", "time_zone", "group_value",
           "group_runs", "group_exposure", "DEFAULT_GROUP_BY"]

#: Keys computed from the run (any other key is a tag).
BUILTIN_KEYS = ("day", "dir", "namespace", "controller", "road", "speed", "seed", "run")
#: The group of the runs without a value for a key.
NONE = "(none)"
DEFAULT_GROUP_BY = ("day",)
_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")


def parse_group_by(text: str | None) -> tuple[str, ...]:
    """``"seat,day"`` -> ``("seat", "day")``; None -> :data:`DEFAULT_GROUP_BY`."""
    if text is None:
        return DEFAULT_GROUP_BY
    keys = tuple(k.strip() for k in text.split(","))
    for k in keys:
        if not _KEY_RE.fullmatch(k):
            raise AnalysisError(f"--group-by {text!r}: {k!r} is not a key (keys: "
                              f"{', '.join(BUILTIN_KEYS)}, or a tag name such as seat or "
                              "driver)")
    if len(set(keys)) != len(keys):
        raise AnalysisError(f"--group-by {text!r} names a key twice")
    return keys


def time_zone(name: str | None) -> _dt.tzinfo:
    """The ``--tz`` zone (IANA name, e.g. ``Europe/Berlin``); None or ``UTC``: UTC."""
    if name is None or name.upper() == "UTC":
        return _dt.timezone.utc
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError):
        raise AnalysisError(f"--tz {name!r} is not a time zone (an IANA name such as "
                          "Europe/Berlin, or UTC)") from None


def _tag(key: str, path: Path, summary: dict) -> str | None:
    custom = summary.get("custom_data") or {}
    if custom.get(key) not in (None, ""):
        return str(custom[key])
    value = None
    for part in path.parts:
        k, sep, v = part.partition("=")
        if sep and k == key and v:
            value = v
    return value


def _day(start_ns: int, tz: _dt.tzinfo) -> str:
    t = _dt.datetime.fromtimestamp(start_ns / 1e9, tz=_dt.timezone.utc).astimezone(tz)
    return t.date().isoformat()


def group_value(key: str, path: Path, name: str, summary: dict, tz: _dt.tzinfo) -> str:
    """The value of ``key`` for one run (:data:`NONE` when it has none)."""
    scen = summary.get("scenario") or {}
    if key == "day":
        v = _day(summary["start_ns"], tz)
    elif key == "dir":
        v = path.parent.as_posix()
    elif key == "namespace":
        v = summary.get("namespace")
    elif key == "controller":
        v = scen.get("controller")
    elif key == "road":
        v = scen.get("road_class")
    elif key == "speed":
        v = None if scen.get("speed_kmh") is None else f"{scen['speed_kmh']:g}"
    elif key == "seed":
        v = scen.get("seed")
    elif key == "run":
        v = name
    else:
        v = _tag(key, path, summary)
    return NONE if v is None or v == "" else str(v)


def group_runs(runs: list[tuple[Path, str, dict]], keys: tuple[str, ...],
               tz: _dt.tzinfo) -> dict[tuple[str, ...], list[tuple[str, dict]]]:
    """``{(value, ...): [(name, summary), ...]}``, groups and members sorted."""
    groups: dict[tuple[str, ...], list[tuple[str, dict]]] = {}
    for path, name, summary in runs:
        g = tuple(group_value(k, path, name, summary, tz) for k in keys)
        groups.setdefault(g, []).append((name, summary))
    return {g: sorted(groups[g], key=lambda m: (m[1]["start_ns"], m[0]))
            for g in sorted(groups)}


def _finite(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


def group_exposure(members: list[tuple[str, dict]], tz: _dt.tzinfo) -> dict:
    """The daily exposure of a group's runs (see the module doc); JSON-ready.

    Returns ``daily_exposure(...).as_dict()`` (``a8_m_s2``, ``vdv_m_s175``, the values
    reached, ``time_to_*_s``, ``exposure_s`` ...) plus ``runs``, ``run_names``,
    ``missing_samples``, ``days`` (the dates the runs start on), ``start_ns``, ``end_ns``
    and ``notes``.
    """
    parts = [PartialExposure(aw_m_s2=s["aw_rms"], duration_s=s["duration_s"],
                             vdv_m_s175=s["vdv"], label=name) for name, s in members]
    out = daily_exposure(parts).as_dict()
    days = sorted({_day(s["start_ns"], tz) for _n, s in members})
    notes = []
    if len(days) > 1:
        notes.append(f"the runs start on {len(days)} days ({days[0]} to {days[-1]}): A(8) "
                     "is a daily exposure; group by day")
    if out["exposure_s"] > 24 * 3600:
        notes.append(f"{out['exposure_s'] / 3600:.1f} h of exposure in one group: more "
                     "than a day")
    missing = sum(int(s.get("missing_samples") or 0) for _n, s in members)
    if missing:
        notes.append(f"{missing} accelerometer samples are missing from the runs' records; "
                     "the exposure time counts only the samples recorded")
    out.update(runs=len(members), run_names=[n for n, _s in members],
               missing_samples=missing, days=days,
               start_ns=min(s["start_ns"] for _n, s in members),
               end_ns=max(s["end_ns"] for _n, s in members), notes=notes)
    return {k: _finite(v) if isinstance(v, float) else v for k, v in out.items()}

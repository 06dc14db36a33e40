"""One run of a fleet: its comfort numbers, read from its bag (the fleet analysis' job).

:func:`summarize_run` is what ``seatstack analyze`` runs once per run, serially or on a Dask
worker. It reads only what the daily exposure needs (the accelerometer, the live monitor's
four metric topics and /diagnostics; not the state, command or tyre force), recomputes the
ISO 2631-1 metrics exactly as the single-bag report does
(:func:`.metrics.comfort_result`), and returns a small JSON-ready dict of numbers: no
figures, no arrays, nothing that depends on where or when it ran, so a cluster run gives
the same dicts as a serial one and a cached dict stands for a fresh one.

The exposure of a run: ``duration_s = n_samples / fs_hz`` [s], the accelerometer record
evaluated, with ``aw_rms`` [m/s^2] and ``vdv`` [m/s^1.75] over the same samples (so
``aw_rms**2 * duration_s`` and ``vdv**4`` are the integrals of a_w(t)^2 and a_w(t)^4 that the
daily figures add up). Samples missing from the record are counted
(``missing_samples``), not added to the duration.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from seat_sim.params import GRAVITY_M_S2

from seat_common.errors import BagError
from .extract import ROLES, find_bag_dir, load_run

__all__ = ["FleetOptions", "RunJob", "summarize_run", "READ_ROLES", "namespace_remap"]

#: The roles a fleet job decodes: the accelerometer, the monitor's metrics, /diagnostics.
READ_ROLES = frozenset({"imu", "aw_rms", "mtvv", "vdv", "crest_factor", "diagnostics"})


@dataclass(frozen=True)
class FleetOptions:
    """The analysis options that change a run's numbers (and so its cache key).

    gravity_m_s2 : subtracted from ``linear_acceleration.z`` [m/s^2].
    fs_hz : accelerometer rate [Hz]; None: from the stamps.
    remap : ``((role, topic), ...)``, sorted; empty: the graph's names, or the run's
        namespace found from its topics (:func:`namespace_remap`).
    code_version : what computed the numbers (:func:`.fleet_cache.code_version`).
    """

    gravity_m_s2: float = GRAVITY_M_S2
    fs_hz: float | None = None
    remap: tuple[tuple[str, str], ...] = ()
    code_version: str = ""


@dataclass(frozen=True)
class RunJob:
    """The item of one job: a run directory (or bag directory) and the options."""

    path: str
    options: FleetOptions = field(default_factory=FleetOptions)


def namespace_remap(topics: dict[str, str]) -> tuple[str, dict[str, str]]:
    """The ROS namespace a run was recorded under, and the remap that reads it.

    ``seatstack run --namespace /bus7`` records ``/bus7/seat/imu`` and so on. If the default
    accelerometer topic is absent and exactly one ``sensor_msgs/msg/Imu`` topic ends with
    it, its prefix is the namespace and every role is read under it. Returns
    ``("/", {})`` for the root namespace (or when it cannot tell).
    """
    imu = ROLES["imu"]
    if imu in topics:
        return "/", {}
    cands = [t for t, ty in topics.items()
             if t.endswith(imu) and t != imu and ty == "sensor_msgs/msg/Imu"]
    if len(cands) != 1:
        return "/", {}
    ns = cands[0][: -len(imu)]
    return ns, {role: ns + topic for role, topic in ROLES.items()
                if topic.startswith("/") and ns + topic in topics}


def _custom_data(bag_dir: Path) -> dict[str, str]:
    from seat_common.bag.metadata import read_metadata
    try:
        return dict(read_metadata(bag_dir).custom_data or {})
    except (BagError, OSError, ValueError, KeyError, TypeError):
        return {}


def _scenario(d) -> dict:
    """The run's scenario, its source named without a path (a cached summary stands for
    the same bag wherever the fleet is)."""
    from .scenario import scenario
    scen = scenario(d)
    src = scen.get("source") or ""
    scen["source"] = "params.yaml" if src.endswith("params.yaml") else (src or None)
    return scen


def summarize_run(job: RunJob) -> dict:
    """The comfort numbers of one run (see the module doc); JSON-ready, deterministic.

    Returns
    -------
    dict with ``aw_rms`` [m/s^2], ``vdv`` [m/s^1.75], ``mtvv`` [m/s^2], ``crest_factor``,
    ``peak_m_s2``, ``duration_s`` [s], ``n_samples``, ``fs_hz``, ``missing_samples``,
    ``aw_rms_gapfilled``, the live ``aw_rms_monitor`` / ``vdv_monitor`` and ``agrees``,
    ``comfort`` (Table 4 labels), ``start_ns`` / ``end_ns`` (first and last accelerometer log
    time, the recorder's clock, ns since the epoch), ``namespace``, ``imu_topic``,
    ``scenario`` (road, speed, controller, seed), ``custom_data`` (the bag's
    ``metadata.yaml`` tags), ``bytes`` (size of the bag's .mcap files) and ``notes``.

    Raises
    ------
    BagError
        (and the other user errors) for a bag that cannot be analysed: missing, truncated,
        corrupt, no accelerometer, less than 1 s.
    """
    from .metrics import comfort_result
    opts = job.options
    remap = dict(opts.remap)
    bag_dir = find_bag_dir(job.path)
    ns = "/"
    if not remap:
        from seat_common.bag.reader import BagReader
        ns, remap = namespace_remap(dict(BagReader(bag_dir).topics))
    d = load_run(job.path, remap, only=READ_ROLES)
    c = comfort_result(d, gravity_m_s2=opts.gravity_m_s2, fs_hz=opts.fs_hz)
    s = c.summary()
    missing = int(c.a_grid_m_s2.size - c.a_m_s2.size)
    log = d.imu_log_ns
    return {
        "aw_rms": s["aw_rms"], "vdv": s["vdv"], "mtvv": s["mtvv"],
        "crest_factor": s["crest_factor"], "peak_m_s2": s["peak_m_s2"],
        "duration_s": s["duration_s"], "n_samples": s["n_samples"], "fs_hz": s["fs_hz"],
        "fs_source": s["fs_source"], "missing_samples": missing,
        "aw_rms_gapfilled": s["aw_rms_gapfilled"],
        "aw_rms_monitor": s["aw_rms_monitor"], "vdv_monitor": s["vdv_monitor"],
        "rel_diff_aw_rms": s["rel_diff"].get("aw_rms"), "agrees": s["agrees"],
        "comfort": s["comfort"],
        "dropped_nonfinite": s["dropped_nonfinite"],
        "dropped_backwards": s["dropped_backwards"],
        "start_ns": int(log[0]) if log.size else int(d.t0_ns),
        "end_ns": int(log[-1]) if log.size else int(d.t0_ns),
        "namespace": ns, "imu_topic": d.roles.get("imu"),
        "scenario": _scenario(d), "custom_data": _custom_data(bag_dir),
        "bytes": sum(p.stat().st_size for p in sorted(bag_dir.glob("*.mcap"))),
        "notes": list(d.notes) + list(c.notes),
    }

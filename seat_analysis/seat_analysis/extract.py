"""Turn a recorded run (a rosbag2 MCAP directory) into numpy arrays, SI units.

Topic names default to the graph's contract (seat_common.interfaces); ``remap`` maps a role
(``imu``, ``state``, ``command``, ``tyre``, ``aw_rms`` ...) to another topic name so bags from
other layouts can be analysed.

The decoder is :mod:`seat_analysis.fastbag` (MCAP indexes and numpy over the CDR bytes; the
diagnostics through :func:`seat_common.cdr.read_diagnostic_array`): no ROS needed. Another
decoder can fill the same :class:`RunData` (``decoder``): the tests compare it with one that
deserialises every message with rclpy (tests/rclpy_reference.py).
"""
from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from seat_common.interfaces import (CMD_FALLBACK_LQR, CMD_NOTICE_PASSIVE, RECORDED_TOPICS,
                                    TOPICS)

from seat_common.bag.reader import BagReader
from seat_common.cdr import CdrError, read_diagnostic_array
from seat_common.errors import BagError

__all__ = ["RunData", "load_run", "find_bag_dir", "ROLES", "ROLE_TYPES", "METRIC_ROLES"]


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


#: role -> default topic (absolute, root namespace)
ROLES = {f.name: _absolute(getattr(TOPICS, f.name)) for f in fields(TOPICS)}

_TYPES = {_absolute(k): v for k, v in RECORDED_TOPICS.items()}
#: role -> the message type its topic must have
ROLE_TYPES = {role: _TYPES[topic] for role, topic in ROLES.items() if topic in _TYPES}
#: roles of the comfort monitor's metric topics (std_msgs/Float64)
METRIC_ROLES = ("aw", "running_rms", "aw_rms", "mtvv", "vdv", "crest_factor")
_MONITOR_BAG = "comfort"


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def find_bag_dir(path: str | Path) -> Path:
    """Accept a bag directory, or a ``seatstack run`` directory holding ``graph/``."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"bag {str(p)!r} does not exist")
    if (p / "graph" / "metadata.yaml").exists() or (p / "graph").is_dir():
        return p / "graph"
    return p


@dataclass
class RunData:
    """Arrays of one recorded run. Times are seconds from the first IMU stamp.

    imu_t, accel : (n,) stamp [s] and linear_acceleration.z [m/s^2] (includes gravity);
    imu_stamp_ns, imu_log_ns, imu_publish_ns : the IMU stamps, receive and send times [ns];
    state_t, x : (m,) and (m, 7) state [SI] (z1, z1dot, z2, z2dot, z3, z3dot, Fa);
    tyre_dyn : (m,) dynamic tyre force from the state's wheel effort [N];
    tyre_stamp_ns, tyre_force_n : the /bus/tyre_force topic, stamp [ns] and force.z [N];
    cmd_stamp_ns, cmd_log_ns, cmd_publish_ns, u : commands (stamp = stamp of the state they
    answer); cmd_notice : True for the controller's fail-passive notices (u = 0, not an
    answer); cmd_fallback : True for an MPC answer that is the LQR command (solve over its
    budget); applied_stamp_ns, applied_u, applied_why, applied_age : the plant's own record
    (/seat/applied) of the command applied over each step k -> k+1: stamp of state k [ns], u
    [-], reason code (seat_common.interfaces.APPLIED_REASONS) and age of the command [steps]; state_stamp_ns, state_log_ns, state_publish_ns : the states' stamps, receive and
    send times [ns]; metrics : {name: (t [s], value)} as logged live; metrics_source : the bag
    they came from; diagnostics : list of (log time [ns], status dict); roles : role -> topic
    used; notes : what was missing or skipped, one sentence each.
    """

    path: Path
    t0_ns: int = 0
    imu_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    accel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    imu_frame: str = ""
    imu_frames: list = field(default_factory=list)
    imu_stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    imu_log_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    imu_publish_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state_stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state_log_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state_publish_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    tyre_dyn: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tyre_stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    tyre_force_n: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cmd_stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cmd_log_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cmd_publish_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cmd_notice: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    cmd_fallback: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    applied_stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    applied_u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    applied_why: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    applied_age: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    metrics: dict = field(default_factory=dict)
    metrics_source: str = ""
    diagnostics: list = field(default_factory=list)
    topics: dict = field(default_factory=dict)
    roles: dict = field(default_factory=dict)
    state_malformed: int = 0
    notes: list = field(default_factory=list)

    def last_diagnostic(self, name_contains: str) -> dict | None:
        """Key/values of the last /diagnostics status whose name contains the text."""
        for _t, st in reversed(self.diagnostics):
            if name_contains in st["name"]:
                return st
        return None


def _roles(remap: dict[str, str] | None) -> dict[str, str]:
    roles = dict(ROLES)
    for role, topic in (remap or {}).items():
        if role not in roles:
            raise BagError(f"--topic {role}={topic}: unknown role {role!r} (roles: "
                           f"{', '.join(sorted(roles))})")
        roles[role] = _absolute(topic)
    return roles


def _check_types(bag_dir: Path, topics: dict, roles: dict, require_imu: bool) -> None:
    if require_imu and roles["imu"] not in topics:
        have = ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items())) or "none"
        raise BagError(f"bag {str(bag_dir)!r} has no accelerometer topic {roles['imu']!r} "
                       f"(topics: {have}); use --topic imu=NAME")
    for role, want in ROLE_TYPES.items():
        t = roles[role]
        if t in topics and topics[t] != want:
            raise BagError(f"topic {t!r} ({role}) has type {topics[t]}, expected {want}")


def load_run(path: str | Path, remap: dict[str, str] | None = None,
             require_imu: bool = True, *, decoder: Callable | None = None,
             progress: Callable[[int, int], None] | None = None,
             only: Collection[str] | None = None) -> RunData:
    """Read a run's bag into :class:`RunData` (see module doc for ``remap``).

    Parameters
    ----------
    path : path
        A bag directory, or a ``seatstack run`` directory (its ``graph/`` bag is read; the
        live metrics come from ``comfort/`` when the graph bag has none).
    remap : dict of str to str, optional
        Role -> topic name.
    require_imu : bool
        Raise :class:`BagError` when the accelerometer topic is absent.
    decoder : callable, optional
        ``decoder(reader, data, roles, progress)`` fills ``data``; default the fast numpy
        decoder.
    progress : callable, optional
        ``progress(done_bytes, total_bytes)`` while reading (the default decoder).
    only : collection of str, optional
        Decode only these roles (e.g. ``{"imu", "aw_rms"}`` for the comfort figures alone);
        the others are left empty. Default: every role.

    Raises
    ------
    BagError
        Missing path, empty, truncated or corrupt bag, no accelerometer topic, a topic of the
        wrong type for its role, an unknown role.
    """
    bag_dir = find_bag_dir(path)
    reader = BagReader(bag_dir)
    topics = dict(reader.topics)
    roles = _roles(remap)
    _check_types(bag_dir, topics, roles, require_imu)
    d = RunData(bag_dir, topics=topics, roles={r: t for r, t in roles.items() if t in topics})
    loader = _load_fast if decoder is None else decoder
    read = roles if only is None else {r: t for r, t in roles.items() if r in only}
    loader(reader, d, read, progress)
    if not d.metrics:
        _monitor_bag_metrics(Path(path), bag_dir, d, roles, decoder)
    elif not d.metrics_source:
        d.metrics_source = str(bag_dir)
    return d


def _monitor_bag_metrics(path: Path, bag_dir: Path, d: RunData, roles: dict, decoder
                         ) -> None:
    """Live metrics from the monitor's own bag (``<run>/comfort``) if the graph bag has none."""
    mon = path / _MONITOR_BAG
    if bag_dir == path or not mon.is_dir():
        return
    try:
        m = load_run(mon, {r: roles[r] for r in METRIC_ROLES}, require_imu=False,
                     decoder=decoder)
    except BagError as exc:
        d.notes.append(f"the monitor's own bag {mon} cannot be read: {exc}")
        return
    shift_s = (m.t0_ns - d.t0_ns) * 1e-9       # the monitor bag's times -> this run's t0
    d.metrics = {k: (np.asarray(t, dtype=float) + shift_s, v) for k, (t, v) in m.metrics.items()}
    d.metrics_source = str(mon)


def _finish(d: RunData, imu_ns, acc, st_ns, xs, c_ns, metric_log) -> None:
    imu_ns = np.asarray(imu_ns, dtype=np.int64)
    st_ns = np.asarray(st_ns, dtype=np.int64)
    t0 = int(imu_ns[0]) if imu_ns.size else (int(st_ns[0]) if st_ns.size else 0)
    d.t0_ns = t0
    d.imu_stamp_ns = imu_ns
    d.imu_t = (imu_ns - t0) * 1e-9
    d.accel = np.asarray(acc, dtype=float)
    d.state_stamp_ns = st_ns
    d.state_t = (st_ns - t0) * 1e-9
    d.x = np.asarray(xs, dtype=float).reshape(-1, 7)
    d.cmd_stamp_ns = np.asarray(c_ns, dtype=np.int64)
    d.metrics = {k: ((np.asarray(t, dtype=np.int64) - t0) * 1e-9, np.asarray(v, dtype=float))
                 for k, (t, v) in metric_log.items()}
    if d.state_malformed:
        d.notes.append(f"{d.state_malformed} state messages with fewer than 3 joints were "
                       "skipped")


def _load_fast(reader: BagReader, d: RunData, roles: dict, progress) -> None:
    from .fastbag import read_topics
    want = {}
    by_topic = {}
    for role, topic in roles.items():
        if topic in d.topics and (role in ("imu", "state", "command", "applied", "tyre",
                                                           "diagnostics")
                                  or role in METRIC_ROLES):
            want[topic] = d.topics[topic]
            by_topic[topic] = role
    data = read_topics(reader.bag_dir, want, progress=progress)
    get = {by_topic[t]: v for t, v in data.items()}

    def stamps(td) -> np.ndarray:
        return td.columns["stamp_sec"] * 1_000_000_000 + td.columns["stamp_nanosec"]

    imu_ns, acc = np.zeros(0, np.int64), np.zeros(0)
    if "imu" in get and get["imu"].count:
        td = get["imu"]
        imu_ns, acc = stamps(td), td.columns["az"]
        d.imu_log_ns, d.imu_publish_ns = td.log_ns, td.publish_ns
        d.imu_frames = list(td.frames)
        d.imu_frame = td.frames[-1] if td.frames else ""
    st_ns, xs = np.zeros(0, np.int64), np.zeros((0, 7))
    if "state" in get and get["state"].count:
        td = get["state"]
        ok = td.ok
        d.state_malformed = int((~ok).sum())
        if ok.any():
            c = td.columns
            st_ns = stamps(td)[ok]
            xs = np.column_stack([c["position0"], c["velocity0"], c["position1"],
                                  c["velocity1"], c["position2"], c["velocity2"],
                                  c["effort0"]])[ok]
            d.tyre_dyn = c["effort2"][ok]
            d.state_log_ns, d.state_publish_ns = td.log_ns[ok], td.publish_ns[ok]
    c_ns = np.zeros(0, np.int64)
    if "command" in get and get["command"].count:
        td = get["command"]
        c_ns, d.u = stamps(td), td.columns["z"]
        d.cmd_notice = td.columns["x"] == CMD_NOTICE_PASSIVE
        d.cmd_fallback = td.columns["y"] == CMD_FALLBACK_LQR
        d.cmd_log_ns, d.cmd_publish_ns = td.log_ns, td.publish_ns
    if "applied" in get and get["applied"].count:
        td = get["applied"]
        _set_applied(d, stamps(td), td.columns["z"], td.columns["x"], td.columns["y"])
    if "tyre" in get and get["tyre"].count:
        td = get["tyre"]
        d.tyre_stamp_ns, d.tyre_force_n = stamps(td), td.columns["fz"]
    if "diagnostics" in get and get["diagnostics"].count:
        td = get["diagnostics"]
        for t, raw in zip(td.log_ns.tolist(), td.raw):
            try:
                statuses = read_diagnostic_array(raw)
            except CdrError as exc:
                raise BagError(f"bag {str(d.bag_dir)!r}: a /diagnostics message is not a "
                               f"DiagnosticArray ({exc})") from None
            d.diagnostics.extend((t, st) for st in statuses)
    metric_log = {role: (get[role].log_ns, get[role].columns["data"])
                  for role in METRIC_ROLES if role in get and get[role].count}
    _finish(d, imu_ns, acc, st_ns, xs, c_ns, metric_log)


def _set_applied(d: RunData, stamp_ns, u, why, age) -> None:
    """The applied-command record, sorted by stamp (the recorder may interleave)."""
    order = np.argsort(stamp_ns, kind="stable")
    d.applied_stamp_ns = np.asarray(stamp_ns, dtype=np.int64)[order]
    d.applied_u = np.asarray(u, dtype=float)[order]
    d.applied_why = np.rint(np.asarray(why, dtype=float)[order]).astype(np.int64)
    d.applied_age = np.rint(np.asarray(age, dtype=float)[order]).astype(np.int64)

"""What the plant applied, read back from a recorded bag (no rclpy here).

The plant publishes its own record of every step on ``/seat/applied`` (docs/interfaces.md):
for step k -> k+1, stamped with state k, the command u applied, why (fresh, held, passive,
refused, conflict) and the age of that command in steps (k minus the state it answered).
That record is the authority on what the plant did: the recorder's copy of the commands can
lack the last commands of a SIGKILLed controller (a fact of DDS), the plant's record cannot.

* :func:`rule_violations` checks the plant's command rule on every recorded step: a fresh
  command has age 0, a held or refused one an age below the command timeout, passive steps
  (and conflict steps) apply u = 0, and a step is passive exactly when its command is at
  least the timeout old.
* :func:`passive_trips` finds every switch to fail-passive in the record: the first passive
  step after the plant applied a command, the command it had held (the state it answered),
  the reaction in steps (that command's age at the switch: the command timeout by the
  rule), and how long the plant stayed passive.

An independent check of the physics: the actuator force is a first-order lag of the command,
and its row of the exact ZOH model is decoupled from the other states, ``Fa[k+1] = a Fa[k] +
b u[k]`` with ``a = exp(-dt/Ta)`` and ``b = (1 - a) ka``. So the command applied over each
step also follows from two consecutive recorded states, ``u[k] = (Fa[k+1] - a Fa[k]) / b``
(:func:`applied_commands`), and it must agree with the record (to ~1e-14).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

__all__ = ["ActuatorModel", "Applied", "Trip", "applied_commands", "passive_trips",
           "rule_violations", "plant_segments", "bag_integrity", "ZERO_TOL"]

#: |u| below this is "no command" (the reconstruction is exact to ~1e-14).
ZERO_TOL = 1e-9

# the reason codes of /seat/applied (seat_common.interfaces.APPLIED_*; not imported, so this
# module needs no plant package)
_FRESH, _HELD, _PASSIVE, _REFUSED, _CONFLICT, _FOREIGN = 0, 1, 2, 3, 4, 6
#: reasons of a step that applied a command (the fresh one, or the one held)
_APPLYING = (_FRESH, _HELD, _REFUSED, _FOREIGN)


@dataclass(frozen=True)
class ActuatorModel:
    """``Fa[k+1] = a Fa[k] + b u[k]``; ``dt_ns`` the plant step."""

    a: float
    b: float
    dt_ns: int

    @classmethod
    def from_params(cls, params=None, dt_s: float = 1e-3) -> ActuatorModel:
        """The row of the plant's exact discretisation (the same ``discretize`` as the node)."""
        from seat_sim.discrete import discretize
        from seat_sim.params import TABLE1
        m = discretize(params or TABLE1, dt_s)
        row = np.asarray(m.Ad[6], dtype=float)
        if np.any(row[:6] != 0.0) or m.Hd[6] != 0.0:
            raise ValueError("the actuator-force row of Ad is not decoupled; this check "
                             "needs Fa[k+1] = a Fa[k] + b u[k]")
        return cls(float(row[6]), float(m.Bd[6]), int(round(dt_s * 1e9)))


@dataclass
class Applied:
    """Per interval between two consecutive published plant states of one plant run.

    k0, n : (m,) first step index of the interval and its number of steps (1 normally,
    more when the recorder lost states); u : (m,) the command applied (exact when n == 1;
    for n > 1 the one constant command that explains the interval); zero : (m,) u = 0
    throughout (pure decay); fa0, fa1 : (m,) the force at the start and end of the
    interval [N].
    """

    k0: np.ndarray
    n: np.ndarray
    u: np.ndarray
    zero: np.ndarray
    fa0: np.ndarray
    fa1: np.ndarray


@dataclass(frozen=True)
class Trip:
    """One switch of the plant to fail-passive (u = 0), from its record (/seat/applied).

    k_onset : the first passive step of the stretch in the record; stamp_ns : its stamp;
    k_cmd : the state answered by the command the plant had been holding (a later command
    that arrives already older than the timeout is accepted and never applied: the stretch
    goes on with it); steps : that command's age at
    k_onset, the watchdog's reaction in plant steps; exact : the step before k_onset is in
    the record (so k_onset is the switch itself and ``steps`` is exact; otherwise the switch
    lies in a stretch the recorder lost and ``steps`` bounds it from above, ``steps_min``
    from below); reaction_ms : steps in ms of plant time; u_held : the command applied on
    the last recorded step before the switch; passive_steps : steps from k_onset to the last
    passive step of the stretch (holes bridged where the command is the same on both sides:
    no other was accepted in between); resumed : the stretch ended with a step that applied
    a command (False: it lasted to the end of the record, or another u = 0 reason followed).
    """

    k_onset: int
    stamp_ns: int
    k_cmd: int
    steps: int
    steps_min: int
    exact: bool
    reaction_ms: float
    u_held: float
    passive_steps: int
    resumed: bool

    def as_dict(self) -> dict:
        return asdict(self)


def plant_segments(stamp_ns: np.ndarray, dt_ns: int = 1_000_000) -> list[np.ndarray]:
    """Split state samples (in recorded order) into plant runs: indices of each run.

    A run's stamps are ``t0 + k dt``: strictly increasing on one grid. A restarted plant
    starts a new grid (new ``t0``), so a stamp that is not later by a whole number of steps
    starts a new run. Samples that fit the current run are kept, others start the next one.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    if stamp_ns.size == 0:
        return []
    order = np.argsort(stamp_ns, kind="stable")
    s = stamp_ns[order]
    d = np.diff(s)
    cut = np.nonzero((d <= 0) | (d % dt_ns != 0))[0] + 1
    return [order[a:b] for a, b in zip(np.r_[0, cut], np.r_[cut, s.size])]


def applied_commands(stamp_ns: np.ndarray, fa: np.ndarray, model: ActuatorModel) -> Applied:
    """The command applied over each interval of one plant run (stamps sorted, one grid),
    recovered from the recorded actuator force."""
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    fa = np.asarray(fa, dtype=float)
    k = (stamp_ns - stamp_ns[0]) // model.dt_ns
    n = np.diff(k)
    f0, f1 = fa[:-1], fa[1:]
    an = model.a ** n
    gain = model.b * (1.0 - an) / (1.0 - model.a)   # b * sum_{i<n} a^i
    u = (f1 - an * f0) / gain                        # exact for n == 1
    scale = np.maximum(1.0, np.abs(f0))
    zero = np.abs(f1 - an * f0) <= ZERO_TOL * model.b + 1e-12 * scale
    u = np.where(zero, 0.0, u)
    return Applied(k[:-1], n, u, zero, f0, f1)


def rule_violations(why: np.ndarray, age: np.ndarray, u: np.ndarray,
                    timeout_steps: int) -> np.ndarray:
    """Indices of records that break the simulator's command rule (seat_sim.nodes.sim_node):

    fresh: age 0; held or refused: 1 <= age < timeout; passive: u = 0 and age >= timeout
    (or -1: no command yet); conflict: u = 0; foreign_publisher (a stranger's command was
    refused; the controller's applied): 0 <= age < timeout. Any other reason is a violation.
    """
    why = np.asarray(why, dtype=np.int64)
    age = np.asarray(age, dtype=np.int64)
    u = np.asarray(u, dtype=float)
    ok = ((why == _FRESH) & (age == 0)) \
        | (np.isin(why, (_HELD, _REFUSED)) & (age >= 1) & (age < timeout_steps)) \
        | ((why == _PASSIVE) & (u == 0.0) & ((age >= timeout_steps) | (age == -1))) \
        | ((why == _CONFLICT) & (u == 0.0)) \
        | ((why == _FOREIGN) & (age >= 0) & (age < timeout_steps))
    return np.flatnonzero(~ok)


def passive_trips(stamp_ns: np.ndarray, why: np.ndarray, age: np.ndarray, u: np.ndarray,
                  dt_ns: int = 1_000_000, t0_ns: int | None = None) -> list[Trip]:
    """Every switch to fail-passive in one plant run's record (stamps on one grid).

    A trip is a stretch of passive steps entered from a step that applied a command (fresh,
    held or refused). The passive start of a
    drive (no command yet, age -1) and u = 0 from a conflict are not trips. ``k`` counts
    steps from ``t0_ns`` (default: the first record's stamp).
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    order = np.argsort(stamp_ns, kind="stable")
    stamp_ns = stamp_ns[order]
    why = np.asarray(why, dtype=np.int64)[order]
    age = np.asarray(age, dtype=np.int64)[order]
    u = np.asarray(u, dtype=float)[order]
    if stamp_ns.size < 2:
        return []
    t0 = int(stamp_ns[0]) if t0_ns is None else int(t0_ns)
    k = (stamp_ns - t0) // dt_ns
    j = k - age                                   # the state the held command answered
    passive = (why == _PASSIVE) & (age >= 0)
    trips: list[Trip] = []
    i, n = 1, k.size
    while i < n:
        if not (passive[i] and why[i - 1] in _APPLYING):
            i += 1
            continue
        # the stretch goes on over passive steps: the next one in the record, or across a
        # hole the recorder left if the command is still the same (no other was accepted,
        # so none was applied in between). A command that arrives too late (already older
        # than the timeout) is accepted but never applied: the stretch goes on with it.
        z = i
        while z + 1 < n and passive[z + 1] and (k[z + 1] == k[z] + 1 or j[z + 1] == j[z]):
            z += 1
        onset, cmd = int(k[i]), int(j[i])
        steps = int(age[i])
        steps_min = int(k[i - 1] + 1 - cmd)
        resumed = z + 1 < n and why[z + 1] in _APPLYING
        trips.append(Trip(onset, int(stamp_ns[i]), cmd, steps, steps_min,
                          bool(k[i - 1] == onset - 1), steps * dt_ns / 1e6, float(u[i - 1]),
                          int(k[z] - onset + 1), bool(resumed)))
        i = z + 1
    return trips


def bag_integrity(bag_dir: str | Path) -> dict:
    """Open a bag with two independent readers and count every message.

    ``rosbags`` (AnyReader over the bag directory: metadata.yaml + MCAP) and Foxglove's
    ``mcap`` reader (each file, with CRC checks). Returns per reader: ok, messages per topic
    or the error.
    """
    bag_dir = Path(bag_dir)
    out: dict = {}
    try:
        from rosbags.highlevel import AnyReader
        counts: dict[str, int] = {}
        with AnyReader([bag_dir]) as reader:
            for conn, _t, _raw in reader.messages():
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
        out["rosbags"] = {"ok": True, "messages": counts, "total": sum(counts.values())}
    except Exception as exc:  # report any reader failure, that is the point
        out["rosbags"] = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    try:
        from mcap.reader import make_reader
        counts = {}
        files = sorted(bag_dir.glob("*.mcap"))
        if not files:
            raise FileNotFoundError(f"no .mcap file in {bag_dir}")
        for f in files:
            with open(f, "rb") as fh:
                reader = make_reader(fh, validate_crcs=True)
                for _schema, channel, _msg in reader.iter_messages():
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
        out["mcap"] = {"ok": True, "messages": counts, "total": sum(counts.values())}
    except Exception as exc:
        out["mcap"] = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    out["ok"] = bool(out["rosbags"]["ok"] and out["mcap"]["ok"]
                     and out["rosbags"].get("messages") == out["mcap"].get("messages"))
    return out

"""Test publisher and listener for the fault-injection tests (real rclpy, real DDS).

Run as a separate process on the test's isolated domain (it inherits ``os.environ``)::

    python tests/inject.py listen --out diag.jsonl [--states states.npy]
    python tests/inject.py imu   --plan '[["nan", 20], ["burst", 10000]]' --log imu.json
    python tests/inject.py state --plan '[["nan", 20], ...]' --log state.json
    python tests/inject.py cmd   --plan '[["valid", 50], ["pos5", 50], ...]' --log cmd.json

``listen`` writes every /diagnostics status as one JSON line (flushed at once, so a test can
read it while the graph runs), and a line ``graph: seat/actuator_cmd`` whenever the number
of publishers on the command topic changes (polled every 10 ms); with ``--states`` it also records the stamp and receive time
of every /seat/state sample it gets (reliable, deep queue) into an ``.npy`` at exit (SIGINT).

``imu`` / ``state`` / ``cmd`` publish corrupted messages on the graph's real topics, block by
block from ``--plan`` (``[kind, count]`` items), then write ``--log`` (JSON: what was sent,
per kind) and exit 0. They first wait until the topic's subscribers (``--subscribers``) have
matched, so nothing is lost to discovery.

- ``imu`` kinds: ``nan``, ``inf`` (non-finite acceleration), ``frame`` (wrong frame_id),
  ``future`` (stamp 100 s ahead), ``backwards`` (stamp 5 s behind), ``valid`` (correct), and
  ``burst`` (as fast as possible, cycling through nan, frame, backwards, future);
  ``["pause", seconds]`` waits. The log holds ``blocks``: [kind, count, t_start, t_end].
- ``state`` kinds: ``nan``, ``inf``, ``huge`` (|x| = 1e6), ``malformed`` (2 joints),
  ``frame`` (wrong frame_id), ``future`` (stamp of a state 1 s ahead), ``backwards``
  (stamp of the state 1 s ago), ``burst`` (cycling through all of them). Every injected
  state carries the marker ``effort[1] = MARKER`` (the plant always publishes 0 there), so
  a test can tell them from the plant's own states in the bag.
- ``cmd``: the injector acts as *the* controller (the real one must be stopped): it answers
  each plant state (``/seat/state``, best effort depth 1) with one command of the current
  block's kind: ``valid`` (u = 0.2), ``nan``, ``inf``, ``ninf``, ``pos5`` (u = +5),
  ``neg5`` (u = -5), ``frame`` (u = 0.3, wrong frame_id), ``future`` (u = 0.45, stamp of
  a state 100 ms ahead), ``backwards`` (u = -0.35, stamp of the state 500 ms ago);
  ``burst`` publishes ``count`` commands (u = 0.9) at once with stamps that match no
  state. The log lists every command sent: ``[stamp_ns, kind, u or None, repr if not
  finite]``.

Delivery of any one sample to a best-effort depth-1 reader, and the plant's applying any one
command, depend on timing; so the kinds whose effect a test must see are confirmed, not
counted on: ``state --until '{"nan": ["lqr_controller", "state_nonfinite"]}'`` sends a kind
on past its count until the named node's counter on /diagnostics has grown, and ``cmd
--until-applied '["valid", "pos5"]'`` until the plant's own record (/seat/applied) shows a
step that applied one of the block's commands. The log's ``confirmed`` says, per kind, whether
that happened within ``--until-limit-s``.

:class:`BagStates` reads a recorded graph bag, the plant's record (``/seat/applied``)
included; :meth:`BagStates.record` gives that record per plant run (:class:`Record`).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time

#: effort[1] of every injected /seat/state (the plant publishes 0.0 there).
MARKER = 4242.0
WRONG_FRAME = "not_the_seat"
DT_NS = 1_000_000

IMU_BURST_CYCLE = ("nan", "frame", "backwards", "future")
#: u sent per command kind; each corrupted kind that must never be applied has its own value
CMD_VALUES = {"valid": 0.2, "nan": math.nan, "inf": math.inf, "ninf": -math.inf,
              "pos5": 5.0, "neg5": -5.0, "frame": 0.3, "future": 0.45, "backwards": -0.35}
CMD_BURST_U = 0.9
#: u of the outsider's commands (test_netns)
OUTSIDER_U = 0.77
STATE_BURST_CYCLE = ("nan", "inf", "huge", "malformed", "frame", "future", "backwards")
#: the state vector (z1, z1dot, z2, z2dot, z3, z3dot, Fa) of injected states, and of the
#: "huge" ones: a test can compute the controller's answer to them
FAKE_X = (0.001, 0.01, 0.0005, 0.005, 0.0002, 0.002, 10.0)
HUGE_X = (1e6, 0.01, -1e6, 0.005, 1e6, 0.002, 1e6)


def _init():
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    return rclpy, stop


def _qos(reliable: bool, depth: int):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT))


def _wait_matched(pub, n: int, stop, limit_s: float = 60.0) -> None:
    deadline = time.monotonic() + limit_s
    while pub.get_subscription_count() < n and not stop.is_set():
        if time.monotonic() > deadline:
            raise SystemExit(f"inject: only {pub.get_subscription_count()} of {n} "
                             f"subscribers matched on {pub.topic_name}")
        time.sleep(0.02)
    time.sleep(0.3)   # the readers' side of the match


class _Spinner:
    """An executor spinning ``node`` on a thread; ``shutdown()`` stops and joins it first
    (destroying a node under a spinning executor aborts the process)."""

    def __init__(self, rclpy, node):
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(node)
        self._stop = threading.Event()
        self._rclpy = rclpy
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            while self._rclpy.ok() and not self._stop.is_set():
                self.ex.spin_once(timeout_sec=0.05)
        except Exception:
            pass

    def shutdown(self, timeout_sec: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout_sec)
        self.ex.shutdown(timeout_sec=timeout_sec)


def _spin_in_background(rclpy, node) -> _Spinner:
    return _Spinner(rclpy, node)


def _stamp(ns: int):
    from builtin_interfaces.msg import Time
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# ------------------------------------------------------------------------------ listen
def listen(args) -> int:
    rclpy, stop = _init()
    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    node = rclpy.create_node("fault_listener")
    out = open(args.out, "w", buffering=1)

    def on_diag(msg):
        t = time.time_ns()
        for s in msg.status:
            level = s.level
            level = int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
            out.write(json.dumps({"t_ns": t, "name": s.name, "level": level,
                                  "message": s.message, "hardware_id": s.hardware_id,
                                  "values": {kv.key: kv.value for kv in s.values}}) + "\n")

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, _qos(True, 1000))
    stamps: list[tuple[int, int]] = []
    if args.states:
        def on_state(msg):
            if len(msg.effort) > 1 and msg.effort[1] == MARKER:
                return
            s = msg.header.stamp
            stamps.append((s.sec * 1_000_000_000 + s.nanosec, time.time_ns()))
        node.create_subscription(JointState, "seat/state", on_state, _qos(True, 5000))
    # the command topic's publishers as the graph shows them, every 10 ms, logged on change
    # (how long a killed node's publisher lingers; when a second one appears)
    graph = {"n": -1}

    def watch_graph():
        n = node.count_publishers("seat/actuator_cmd")
        if n != graph["n"]:
            graph["n"] = n
            out.write(json.dumps({"t_ns": time.time_ns(), "name": "graph: seat/actuator_cmd",
                                  "level": 0, "message": "publishers",
                                  "hardware_id": "", "values": {"publishers": str(n)}}) + "\n")

    node.create_timer(0.01, watch_graph)
    if args.stroke > 0:
        # count plant states beyond the stroke threshold (|z1 - z2| > args.stroke), logged
        # every 0.5 s, so a test can wait until the seat has really come near its end stops
        beyond = {"n": 0}

        def on_stroke(msg):
            if len(msg.position) >= 2 and abs(msg.position[0] - msg.position[1]) > args.stroke:
                beyond["n"] += 1

        def log_stroke():
            out.write(json.dumps({"t_ns": time.time_ns(), "name": "stroke", "level": 0,
                                  "message": "states beyond the threshold", "hardware_id": "",
                                  "values": {"beyond": str(beyond["n"])}}) + "\n")

        node.create_subscription(JointState, "seat/state", on_stroke, _qos(True, 2000))
        node.create_timer(0.5, log_stroke)
    ex = _spin_in_background(rclpy, node)
    with open(args.out + ".ready", "w") as f:
        f.write("ready\n")
    stop.wait()
    ex.shutdown(timeout_sec=1.0)
    if args.states:
        np.save(args.states, np.array(stamps, dtype=np.int64).reshape(-1, 2))
    out.close()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------------------ outsider
def outsider(args) -> int:
    """A participant that tries to see and command the graph for ``--seconds``: it lists the
    topics it discovers, counts the /seat/state samples it receives and publishes a command
    every 10 ms; writes what it got to ``--out`` (JSON)."""
    rclpy, stop = _init()
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    node = rclpy.create_node("outsider")
    got = {"states": 0, "published": 0, "topics": [], "command_readers": 0,
           "first_state_s": None}
    t0 = time.monotonic()

    def on_state(_msg):
        got["states"] += 1
        if got["first_state_s"] is None:
            got["first_state_s"] = round(time.monotonic() - t0, 2)

    node.create_subscription(JointState, "seat/state", on_state, _qos(False, 10))
    pub = node.create_publisher(Vector3Stamped, "seat/actuator_cmd", _qos(True, 10))
    cmd = Vector3Stamped()
    cmd.header.frame_id = "seat_link"
    cmd.vector.z = OUTSIDER_U
    sp = _spin_in_background(rclpy, node)
    seen: set[str] = set()
    after_match = 0
    while not stop.is_set() and time.monotonic() - t0 < args.seconds:
        seen |= {n for n, _t in node.get_topic_names_and_types()}
        got["command_readers"] = max(got["command_readers"], pub.get_subscription_count())
        cmd.header.stamp = _stamp(time.time_ns())
        pub.publish(cmd)
        got["published"] += 1
        if args.until_matched and got["states"] >= 1 and got["command_readers"] >= 2:
            after_match += 1
            if after_match >= args.until_matched:
                break
        time.sleep(0.01)
    got["topics"] = sorted(seen)
    sp.shutdown()
    _write_log(args.out, got)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------------------ imu
def inject_imu(args) -> int:
    rclpy, stop = _init()
    from sensor_msgs.msg import Imu
    node = rclpy.create_node("fault_injector_imu")
    pub = node.create_publisher(Imu, "seat/imu", _qos(True, 12000))
    # stamped on the plant's own sample clock (its newest state), not on the wall clock: a
    # plant whose first answer came late runs its stamps behind the wall clock, and a
    # "backwards" sample must be behind what the monitor has seen, whatever that lag
    plant = _LatestState(node)
    spinner = _spin_in_background(rclpy, node)
    _wait_matched(pub, args.subscribers, stop)
    sent: dict[str, int] = {}

    def make(kind: str) -> Imu:
        m = Imu()
        m.header.frame_id = "seat_link"
        m.orientation_covariance[0] = -1.0
        m.angular_velocity_covariance[0] = -1.0
        now = plant.stamp_ns or time.time_ns()
        m.header.stamp = _stamp(now)
        m.linear_acceleration.z = 9.80665
        if kind == "nan":
            m.linear_acceleration.z = math.nan
        elif kind == "inf":
            m.linear_acceleration.z = math.inf
        elif kind == "frame":
            m.header.frame_id = WRONG_FRAME
        elif kind == "future":
            m.header.stamp = _stamp(now + 100 * 1_000_000_000)
        elif kind == "backwards":
            m.header.stamp = _stamp(now - 5 * 1_000_000_000)
        elif kind != "valid":
            raise SystemExit(f"inject imu: unknown kind {kind!r}")
        return m

    blocks = []
    for kind, count in args.plan:
        if kind == "pause":
            time.sleep(float(count))
            continue
        t_block = time.time_ns()
        for i in range(int(count)):
            if stop.is_set():
                break
            k = IMU_BURST_CYCLE[i % len(IMU_BURST_CYCLE)] if kind == "burst" else kind
            pub.publish(make(k))
            sent[k if kind != "burst" else f"burst_{k}"] = sent.get(
                k if kind != "burst" else f"burst_{k}", 0) + 1
            if kind != "burst":
                time.sleep(0.002)
        blocks.append([kind, int(count), t_block, time.time_ns()])
        time.sleep(args.gap)
    time.sleep(1.0)   # let the reliable writer deliver the last samples
    _write_log(args.log, {"sent": sent, "blocks": blocks})
    spinner.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------------------ state
class _LatestState:
    """Newest plant state stamp (own injected states filtered out by the marker)."""

    def __init__(self, node, reliable: bool = False):
        from sensor_msgs.msg import JointState
        self.stamp_ns = 0
        self.count = 0
        self.event = threading.Event()
        self.sub = node.create_subscription(JointState, "seat/state", self._on,
                                            _qos(reliable, 1))

    def _on(self, msg):
        if len(msg.effort) > 1 and msg.effort[1] == MARKER:
            return
        s = msg.header.stamp
        self.stamp_ns = s.sec * 1_000_000_000 + s.nanosec
        self.count += 1
        self.event.set()

    def wait_first(self, stop, limit_s: float = 60.0) -> None:
        deadline = time.monotonic() + limit_s
        while not self.event.wait(0.05):
            if stop.is_set() or time.monotonic() > deadline:
                raise SystemExit("inject: no /seat/state from the plant")


class _Counters:
    """The newest /diagnostics values of every status (by name), as this process gets them."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        self.latest: dict[str, dict] = {}
        self.sub = node.create_subscription(DiagnosticArray, "/diagnostics", self._on,
                                            _qos(True, 1000))

    def _on(self, msg):
        for st in msg.status:
            self.latest[st.name] = {kv.key: kv.value for kv in st.values}

    def value(self, name_suffix: str, key: str) -> int | None:
        for name, values in list(self.latest.items()):
            if name.endswith(name_suffix) and key in values:
                try:
                    return int(values[key])
                except ValueError:
                    return None
        return None

    def wait_value(self, name_suffix: str, key: str, stop, limit_s: float = 30.0) -> int:
        deadline = time.monotonic() + limit_s
        while not stop.is_set():
            v = self.value(name_suffix, key)
            if v is not None:
                return v
            if time.monotonic() > deadline:
                raise SystemExit(f"inject: no {key!r} from {name_suffix!r} on /diagnostics")
            time.sleep(0.05)
        return 0


def inject_state(args) -> int:
    """Publish corrupted states. A kind in ``--until`` ({kind: [status name suffix, counter]})
    is sent on, one every 3 ms past its count, until the node's counter on /diagnostics has
    grown since the block began (or ``--until-limit-s`` passed): the node's state input is
    best effort depth 1, so any one injected state may be replaced by the next plant state
    before the node takes it; this way each such kind is known to have been taken."""
    rclpy, stop = _init()
    from sensor_msgs.msg import JointState
    node = rclpy.create_node("fault_injector_state")
    latest = _LatestState(node)
    counters = _Counters(node)
    pub = node.create_publisher(JointState, "seat/state", _qos(True, 12000))
    ex = _spin_in_background(rclpy, node)
    _wait_matched(pub, args.subscribers, stop)
    latest.wait_first(stop)
    sent: dict[str, int] = {}
    confirmed: dict[str, bool] = {}
    until = args.until or {}

    def make(kind: str) -> JointState:
        m = JointState()
        m.header.frame_id = "seat_link"
        m.name = ["seat", "body", "wheel"]
        base = latest.stamp_ns
        m.header.stamp = _stamp(base + DT_NS // 2)   # between two plant samples
        x = FAKE_X
        m.position = [x[0], x[2], x[4]]
        m.velocity = [x[1], x[3], x[5]]
        m.effort = [x[6], MARKER, 0.0]
        if kind == "nan":
            m.position = [math.nan, 0.0, 0.0]
        elif kind == "inf":
            m.velocity = [0.0, math.inf, 0.0]
        elif kind == "huge":
            x = HUGE_X
            m.position = [x[0], x[2], x[4]]
            m.effort = [x[6], MARKER, 0.0]
        elif kind == "malformed":
            m.name = ["seat", "body"]
            m.position = [0.001, 0.0005]
            m.velocity = [0.01, 0.005]
            m.effort = [10.0, MARKER]
        elif kind == "frame":
            m.header.frame_id = WRONG_FRAME
        elif kind == "future":
            m.header.stamp = _stamp(base + 1000 * DT_NS)
        elif kind == "backwards":
            m.header.stamp = _stamp(base - 1000 * DT_NS)
        else:
            raise SystemExit(f"inject state: unknown kind {kind!r}")
        return m

    for kind, count in args.plan:
        spec = until.get(kind)
        base = counters.wait_value(*spec, stop) if spec else 0
        limit = math.inf
        i = 0
        while not stop.is_set():
            if i >= int(count):
                if spec is None:
                    break
                if counters.value(*spec) > base:
                    confirmed[kind] = True
                    break
                limit = min(limit, time.monotonic() + args.until_limit_s)
                if time.monotonic() > limit:
                    confirmed[kind] = False
                    break
            k = STATE_BURST_CYCLE[i % len(STATE_BURST_CYCLE)] if kind == "burst" else kind
            pub.publish(make(k))
            key = f"burst_{k}" if kind == "burst" else k
            sent[key] = sent.get(key, 0) + 1
            i += 1
            if kind != "burst":
                time.sleep(0.003)
        time.sleep(args.gap)
    time.sleep(1.0)
    _write_log(args.log, {"sent": sent, "confirmed": confirmed})
    ex.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------------------ cmd
class _AppliedWatch:
    """The plant's record (/seat/applied): sets ``hit`` once the plant has applied (fresh,
    held or refused-and-held) a command answering one of the ``watch`` stamps."""

    APPLYING = (0.0, 1.0, 3.0)     # seat_common.interfaces APPLIED_FRESH, _HELD, _REFUSED

    def __init__(self, node):
        from geometry_msgs.msg import Vector3Stamped
        self.lock = threading.Lock()
        self.watch: set[int] = set()
        self.hit = threading.Event()
        self.sub = node.create_subscription(Vector3Stamped, "seat/applied", self._on,
                                            _qos(True, 10000))

    def _on(self, msg):
        if msg.vector.x not in self.APPLYING or msg.vector.y < 0:
            return
        s = msg.header.stamp
        j = s.sec * 1_000_000_000 + s.nanosec - int(msg.vector.y) * DT_NS
        with self.lock:
            if j in self.watch:
                self.hit.set()

    def start(self) -> None:
        with self.lock:
            self.watch = set()
            self.hit.clear()

    def add(self, stamp_ns: int) -> None:
        with self.lock:
            self.watch.add(stamp_ns)


def inject_cmd(args) -> int:
    """Answer each plant state with a (corrupted) command: the injector is the controller.

    A kind in ``--until-applied`` is sent on past its count until the plant's own record
    (/seat/applied) shows a step that applied one of the block's commands (or
    ``--until-limit-s`` passed): whether any one command is applied depends on its arriving
    within the plant's command timeout, so each such kind is known to have been applied.
    Only the first block of a kind that gets confirmed goes on past its count; later blocks
    of a confirmed kind send their count and no more."""
    rclpy, stop = _init()
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from seat_common.polling import PolledSubscription, SubscriptionWaiter
    node = rclpy.create_node("fault_injector_cmd")
    sub = PolledSubscription(node, JointState, "seat/state", _qos(False, 1))
    pub = node.create_publisher(Vector3Stamped, "seat/actuator_cmd", _qos(True, 12000))
    watch = _AppliedWatch(node)
    must_apply = set(args.until_applied or ())
    confirmed: dict[str, bool] = {}
    ex = _spin_in_background(rclpy, node)   # graph events and the record, not the states
    _wait_matched(pub, args.subscribers, stop)
    waiter = SubscriptionWaiter(node, [sub])
    log: list[list] = []
    values = CMD_VALUES
    cmd = Vector3Stamped()

    def send(stamp_ns: int, kind: str, u: float, frame: str = "seat_link") -> None:
        cmd.header.stamp = _stamp(stamp_ns)
        cmd.header.frame_id = frame
        cmd.vector.z = u
        pub.publish(cmd)
        log.append([stamp_ns, kind, None if not math.isfinite(u) else u,
                    repr(u) if not math.isfinite(u) else None])

    def next_state() -> int | None:
        while not stop.is_set():
            if not waiter.wait(0.5):
                continue
            latest = None
            while True:
                r = sub.take()
                if r is None:
                    break
                m = r[0]
                if len(m.effort) > 1 and m.effort[1] == MARKER:
                    continue
                latest = m
            if latest is not None:
                s = latest.header.stamp
                return s.sec * 1_000_000_000 + s.nanosec
        return None

    for kind, count in args.plan:
        if kind == "burst":
            s = next_state() or 0
            for i in range(int(count)):
                send(s + 7 + 1000 * i, "burst", CMD_BURST_U)   # between samples: no state
            # until its reliable readers (the recorder) have acknowledged the burst, every
            # publish on this writer walks their unacknowledged changes (Fast DDS), and the
            # answers that follow would reach the plant too late to be applied
            from seat_common.node import flush_publishers
            flush_publishers([pub], timeout_s=60.0)
            continue
        if kind not in values:
            raise SystemExit(f"inject cmd: unknown kind {kind!r}")
        watch.start()
        limit = math.inf
        i = 0
        while True:
            if i >= int(count):
                if kind not in must_apply or confirmed.get(kind):
                    break
                if watch.hit.is_set():
                    confirmed[kind] = True
                    break
                limit = min(limit, time.monotonic() + args.until_limit_s)
                if time.monotonic() > limit:
                    confirmed[kind] = False
                    break
            s = next_state()
            if s is None:
                break
            i += 1
            watch.add(s)
            if kind == "future":
                send(s + 100 * DT_NS, kind, values[kind])
            elif kind == "backwards":
                send(s - 500 * DT_NS, kind, values[kind])
            elif kind == "frame":
                send(s, kind, values[kind], WRONG_FRAME)
            else:
                send(s, kind, values[kind])
    time.sleep(1.0)
    sent: dict[str, int] = {}
    for _s, k, _u, _r in log:
        sent[k] = sent.get(k, 0) + 1
    _write_log(args.log, {"sent": sent, "commands": log, "confirmed": confirmed})
    ex.shutdown(timeout_sec=1.0)
    sub.destroy()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _write_log(path: str, obj: dict) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ harness
# Used by the tests (imported, not run): a graph of node processes started one by one so a
# test can kill, restart or add single nodes; the listener's /diagnostics log; bag reading.

def _ns_now() -> int:
    return time.time_ns()


class DiagLog:
    """The listener's JSON-lines log of /diagnostics, read as it grows."""

    def __init__(self, path):
        from pathlib import Path
        self.path = Path(path)
        self._pos = 0
        self._items: list[dict] = []

    def statuses(self) -> list[dict]:
        try:
            with open(self.path) as f:
                f.seek(self._pos)
                data = f.read()
        except FileNotFoundError:
            return self._items
        end = data.rfind("\n")
        if end >= 0:
            for line in data[:end].splitlines():
                if line.strip():
                    self._items.append(json.loads(line))
            self._pos += len(data[:end + 1].encode())
        return self._items

    def of(self, name: str, since_ns: int = 0) -> list[dict]:
        """Statuses whose name ends with ``name`` (e.g. 'seat_sim'), received after since."""
        return [s for s in self.statuses() if s["name"].endswith(name) and s["t_ns"] > since_ns]

    def last(self, name: str, since_ns: int = 0) -> dict | None:
        got = self.of(name, since_ns)
        return got[-1] if got else None


class Graph:
    """The node graph as separate processes on the test's domain, started by hand.

    ``root`` gets ``params.yaml`` (from the launcher's own ``build_params``), ``logs/``,
    ``graph/`` (recorder bag), ``comfort/`` (monitor bag) and ``diag.jsonl`` (listener).
    """

    MODULES = {
        "recorder": "seat_telemetry.nodes.recorder_node",
        "monitor": "seat_control.nodes.comfort_monitor_node",
        "controller": "seat_control.nodes.controller_node",
        "road": "road_profile.nodes.road_node",
        "sim": "seat_sim.nodes.sim_node",
    }

    def __init__(self, root, opt, overrides: dict | None = None, listen_states: bool = False,
                 env: dict | None = None):
        from pathlib import Path
        from seatstack.launch.graph import build_params, write_params
        from seatstack.launch.processes import graph_env
        self.root = Path(root)
        (self.root / "logs").mkdir(parents=True, exist_ok=True)
        params = build_params(opt)
        params["recorder"]["ros__parameters"]["bag_dir"] = str(self.root / "graph")
        params["comfort_monitor"]["ros__parameters"]["bag_dir"] = str(self.root / "comfort")
        for node, values in (overrides or {}).items():
            params[node]["ros__parameters"].update(values)
        self.params_file = write_params(params, self.root / "params.yaml")
        self.env = env or graph_env()
        self.procs: dict[str, list] = {}
        self.diag = DiagLog(self.root / "diag.jsonl")
        args = ["listen", "--out", str(self.root / "diag.jsonl")]
        if listen_states:
            args += ["--states", str(self.root / "listener_states.npy")]
        self.script("listener", *args)
        self._wait_file(self.root / "diag.jsonl.ready", 60)

    # -- processes
    #: nice level of the graph's own processes: on a shared, loaded test machine unrelated
    #: processes must not starve the graph (as on a dedicated bench PC); the injectors run
    #: at the normal level, but for GRAPH_LEVEL_SCRIPTS
    NICE = -10

    def _popen(self, name: str, argv: list[str], nice: bool = True):
        import subprocess
        if nice and os.geteuid() == 0:
            argv = ["nice", "-n", str(self.NICE), *argv]
        n = len(self.procs.get(name, []))
        log = open(self.root / "logs" / f"{name}{'' if n == 0 else f'_{n}'}.log", "w")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                             start_new_session=True)
        log.close()
        self.procs.setdefault(name, []).append(p)
        return p

    def start(self, name: str, *ros_args: str, module: str | None = None):
        """Start node ``name`` (a key of MODULES, or any name with ``module``)."""
        mod = module or self.MODULES[name]
        return self._popen(name, [sys.executable, "-m", mod, "--ros-args", "--params-file",
                                  str(self.params_file), *ros_args])

    #: scripts that run at the graph's level: the listener, and the command injector, which
    #: takes the controller's place and must answer within the plant's command timeout as it
    #: does (at the normal level, on a loaded 2-core machine, its answers come too late)
    GRAPH_LEVEL_SCRIPTS = ("listener", "inject_cmd")

    def script(self, name: str, *args: str):
        return self._popen(name, [sys.executable, __file__, *args],
                           nice=(name in self.GRAPH_LEVEL_SCRIPTS))

    def proc(self, name: str):
        return self.procs[name][-1]

    def alive(self, name: str) -> bool:
        return name in self.procs and self.proc(name).poll() is None

    def kill(self, name: str, sig: int = signal.SIGKILL) -> int:
        """Signal the newest ``name`` process group; returns the wall time [ns] just before."""
        t = _ns_now()
        p = self.proc(name)
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            pass
        if sig == signal.SIGKILL:
            p.wait(10)
        return t

    def stop(self, name: str, timeout_s: float = 15.0) -> int | None:
        """SIGINT the newest ``name`` and wait for it; SIGKILL if it does not stop."""
        import subprocess
        p = self.proc(name)
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        return p.returncode

    def stop_all(self) -> None:
        import subprocess
        everything = [p for ps in self.procs.values() for p in ps]
        for p in everything:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 15
        for p in everything:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in everything:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                pass

    # -- waiting
    def log_tail(self, name: str, n: int = 15) -> str:
        files = sorted((self.root / "logs").glob(f"{name}*.log"))
        if not files:
            return ""
        lines = files[-1].read_text(errors="replace").splitlines()
        return "\n".join(lines[-n:])

    def wait(self, what: str, pred, timeout_s: float = 90.0, need: tuple[str, ...] = ()):
        """Poll ``pred()`` until it returns something truthy; fail with context on timeout
        or when a process in ``need`` has died."""
        deadline = time.monotonic() + timeout_s
        while True:
            got = pred()
            if got:
                return got
            for name in need:
                if not self.alive(name):
                    raise AssertionError(f"{name} died while waiting for {what} (rc "
                                         f"{self.proc(name).returncode}):\n"
                                         f"{self.log_tail(name)}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}; "
                                     f"logs in {self.root}")
            time.sleep(0.1)

    @staticmethod
    def _wait_file(path, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not path.exists():
            if time.monotonic() > deadline:
                raise AssertionError(f"{path} did not appear within {timeout_s} s")
            time.sleep(0.05)

    def value(self, status: dict | None, key: str, default=0):
        if status is None or key not in status["values"]:
            return default
        v = status["values"][key]
        try:
            return float(v) if "." in v or "e" in v else int(v)
        except ValueError:
            return v

    def start_graph(self, need_sim_time_s: float = 1.0, timeout_s: float = 120.0) -> None:
        """Recorder, monitor, controller and road, then the plant; wait until it steps."""
        for name in ("recorder", "monitor", "controller", "road"):
            self.start(name)
        self.start("sim")
        self.wait_sim_time(need_sim_time_s, timeout_s=timeout_s)

    def wait_sim_time(self, t_s: float, since_ns: int = 0, timeout_s: float = 90.0) -> dict:
        return self.wait(f"seat_sim at sim time {t_s} s",
                         lambda: next((s for s in reversed(self.diag.of("seat_sim", since_ns))
                                       if float(s["values"].get("sim_time_s", 0)) >= t_s), None),
                         timeout_s, need=("sim",))


class Record:
    """The plant's own record of one plant run: per recorded step k -> k+1 (k from the run's
    first state ``t0``), ``stamp`` (state k), ``pub`` (publish time), ``u`` applied, ``why``
    (seat_common.interfaces.APPLIED_*), ``age`` (k minus the state the command answered, -1
    none); and the run's recorded states ``state_k``, ``x`` (n, 7), ``state_pub``."""

    def __init__(self, **kw) -> None:
        self.__dict__.update(kw)
        self.j = self.k - self.age                      # the state each command answered
        self._row = {int(k): i for i, k in enumerate(self.state_k.tolist())}

    def state(self, k: int):
        """The recorded state k, or None if the recorder lost it."""
        i = self._row.get(int(k))
        return None if i is None else self.x[i]

    def steps_of(self, t_from_ns: int, t_to_ns: int):
        """Mask of the steps the plant decided in [t_from_ns, t_to_ns) of the system clock:
        the record of a step is published (``pub``) the moment the plant chose its command.
        (Not the stamps: they are the steps' deadlines, and a plant that overruns decides
        its steps late.)"""
        return (self.pub >= t_from_ns) & (self.pub < t_to_ns)

    def holes_between(self, k_lo: int, k_hi: int) -> int:
        """Steps strictly between k_lo and k_hi missing from the record."""
        inside = int(((self.k > k_lo) & (self.k < k_hi)).sum())
        return max(0, k_hi - k_lo - 1 - inside)

    def holes(self, mask=None) -> int:
        """Steps between the first and last record (of ``mask``) missing from the record."""
        k = self.k if mask is None else self.k[mask]
        return 0 if k.size == 0 else int(k[-1] - k[0] + 1 - k.size)


class BagStates:
    """Plant and injected messages of a graph bag, decoded with rclpy (BagReader + CDR)."""

    def __init__(self, bag_dir):
        import numpy as np
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState
        from diagnostic_msgs.msg import DiagnosticArray
        from seat_common.bag.reader import BagReader
        from seat_common.interfaces import CMD_NOTICE_PASSIVE
        reader = BagReader(bag_dir)
        st, cm, ap, self.diagnostics = [], [], [], []
        self.topic_counts: dict[str, int] = {}
        for m in reader.messages():
            self.topic_counts[m.topic] = self.topic_counts.get(m.topic, 0) + 1
            if m.topic == "/seat/state":
                msg = deserialize_message(m.data, JointState)
                s = msg.header.stamp
                ok = (len(msg.position) == 3 and len(msg.velocity) == 3
                      and len(msg.effort) == 3)
                marker = len(msg.effort) > 1 and msg.effort[1] == MARKER
                x = ([msg.position[0], msg.velocity[0], msg.position[1], msg.velocity[1],
                      msg.position[2], msg.velocity[2], msg.effort[0]] if ok else [np.nan] * 7)
                st.append((s.sec * 1_000_000_000 + s.nanosec, m.log_time_ns,
                           m.publish_time_ns, marker, msg.header.frame_id, ok, x))
            elif m.topic == "/seat/actuator_cmd":
                msg = deserialize_message(m.data, Vector3Stamped)
                s = msg.header.stamp
                cm.append((s.sec * 1_000_000_000 + s.nanosec, m.log_time_ns,
                           m.publish_time_ns, msg.vector.z, msg.header.frame_id,
                           msg.vector.x == CMD_NOTICE_PASSIVE))
            elif m.topic == "/seat/applied":
                msg = deserialize_message(m.data, Vector3Stamped)
                s = msg.header.stamp
                ap.append((s.sec * 1_000_000_000 + s.nanosec, m.publish_time_ns,
                           msg.vector.z, msg.vector.x, msg.vector.y))
            elif m.topic == "/diagnostics":
                for d in deserialize_message(m.data, DiagnosticArray).status:
                    lv = d.level
                    lv = int.from_bytes(lv, "little") if isinstance(lv, bytes) else int(lv)
                    self.diagnostics.append({"t_ns": m.log_time_ns, "pub_ns": m.publish_time_ns,
                                             "name": d.name, "level": lv,
                                             "message": d.message,
                                             "values": {kv.key: kv.value for kv in d.values}})
        self.all_state_stamp = np.array([r[0] for r in st], dtype=np.int64)
        self.all_state_marker = np.array([r[3] for r in st], dtype=bool)
        plant = [r for r in st if not r[3] and r[5] and r[4] == "seat_link"
                 and all(math.isfinite(v) for v in r[6])]
        self.stamp = np.array([r[0] for r in plant], dtype=np.int64)
        self.log_ns = np.array([r[1] for r in plant], dtype=np.int64)
        self.pub_ns = np.array([r[2] for r in plant], dtype=np.int64)
        self.x = np.array([r[6] for r in plant], dtype=float).reshape(-1, 7)
        self.n_injected_states = int(sum(1 for r in st if r[3]))
        self.cmd_stamp = np.array([r[0] for r in cm], dtype=np.int64)
        self.cmd_log = np.array([r[1] for r in cm], dtype=np.int64)
        self.cmd_pub = np.array([r[2] for r in cm], dtype=np.int64)
        self.cmd_u = np.array([r[3] for r in cm], dtype=float)
        self.cmd_frame = [r[4] for r in cm]
        self.cmd_notice = np.array([r[5] for r in cm], dtype=bool)
        # the plant's own record (/seat/applied), sorted by stamp
        ap.sort(key=lambda r: r[0])
        self.ap_stamp = np.array([r[0] for r in ap], dtype=np.int64)
        self.ap_pub = np.array([r[1] for r in ap], dtype=np.int64)
        self.ap_u = np.array([r[2] for r in ap], dtype=float)
        self.ap_why = np.rint(np.array([r[3] for r in ap], dtype=float)).astype(np.int64)
        self.ap_age = np.rint(np.array([r[4] for r in ap], dtype=float)).astype(np.int64)

    def segments(self):
        """Index arrays of each plant run (a restarted plant starts a new one)."""
        from seatstack.soak import plant_segments
        return plant_segments(self.stamp)

    def record(self, seg: int) -> Record:
        """The plant's record (/seat/applied) of plant run ``seg`` (see :meth:`segments`),
        with the run's states."""
        memo = self.__dict__.setdefault("_records", {})
        if seg in memo:
            return memo[seg]
        idx = self.segments()[seg]
        stamp = self.stamp[idx]
        t0, last = int(stamp.min()), int(stamp.max())
        # the record of step k is stamped with state k: on the run's grid, up to its last state
        m = (self.ap_stamp >= t0) & (self.ap_stamp <= last) & ((self.ap_stamp - t0) % DT_NS == 0)
        memo[seg] = Record(t0=t0, k=(self.ap_stamp[m] - t0) // DT_NS, stamp=self.ap_stamp[m],
                           pub=self.ap_pub[m], u=self.ap_u[m], why=self.ap_why[m],
                           age=self.ap_age[m], state_k=(stamp - t0) // DT_NS, x=self.x[idx],
                           state_pub=self.pub_ns[idx])
        return memo[seg]

    def diag_of(self, name: str) -> list[dict]:
        return [d for d in self.diagnostics if d["name"].endswith(name)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="inject.py", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="mode", required=True)
    lp = sub.add_parser("listen")
    lp.add_argument("--out", required=True)
    lp.add_argument("--states", default="")
    lp.add_argument("--stroke", type=float, default=0.0,
                    help="also count states with |z1 - z2| above this [m]")
    op = sub.add_parser("outsider")
    op.add_argument("--out", required=True)
    op.add_argument("--seconds", type=float, default=10.0)
    op.add_argument("--until-matched", type=int, default=0, metavar="N",
                    help="stop N commands after it has a state and two command readers "
                         "(--seconds is then only the limit)")
    for mode in ("imu", "state", "cmd"):
        ip = sub.add_parser(mode)
        ip.add_argument("--plan", type=json.loads, required=True)
        ip.add_argument("--log", required=True)
        ip.add_argument("--subscribers", type=int, default=2,
                        help="wait for this many subscribers before publishing [2]")
        ip.add_argument("--gap", type=float, default=0.3, help="pause between blocks [s]")
        ip.add_argument("--until-limit-s", type=float, default=60.0,
                        help="longest a block goes on past its count for --until[-applied]")
        if mode == "state":
            ip.add_argument("--until", type=json.loads, default={},
                            help='{kind: [status name suffix, counter]}: send the kind until '
                                 'the counter grew')
        if mode == "cmd":
            ip.add_argument("--until-applied", type=json.loads, default=[],
                            help="[kind, ...]: send the kind until the plant applied one")
    args = p.parse_args(argv)
    return {"listen": listen, "imu": inject_imu, "state": inject_state, "cmd": inject_cmd,
            "outsider": outsider}[args.mode](args)


if __name__ == "__main__":
    sys.exit(main())

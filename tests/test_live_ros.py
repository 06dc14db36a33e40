"""The live view: ``seatstack run --live`` and real WebSocket clients against its bridge.

One real-time drive (real rclpy, Fast DDS, the Foxglove SDK's server in the bridge process)
with four clients of this test's own (``websockets``, seatstack.live.client) connected at
once: a viewer, a client that sends junk and tries to publish a command, one that drops its
TCP connection mid-stream, and one that connects after that. What they received is checked
against the run's bag, read by an independent reader (rosbags), and against the plant's
own record. No count depends on how much CPU the bridge gets (it runs at nice +10, behind
the loop): the fixture stops the drive with Ctrl-C once the clients have had what they are
here for, and the drive's length is only a deadline. The one bound is by design: the bridge
takes at most one sample of a 1 kHz topic per 10 ms period.
"""
from __future__ import annotations

import asyncio
import functools
import json
import os
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from seatstack.live.client import LiveCapture, capture

pytestmark = pytest.mark.ros

#: the drive's length, a deadline only: the fixture stops the run (SIGINT, as Ctrl-C) once
#: the clients have done what they are here for, typically after 2-3 s of driving
DRIVE_S = 90.0
VIEWED = ["/seat/imu", "/comfort/aw_rms", "/diagnostics"]
#: what the viewer and the late client must have had before the run is stopped
VIEWER_GOAL = {"/seat/imu": 101, "/comfort/aw_rms": 11}
LATE_GOAL = 11
#: (client subscriptions, ROS subscriptions) the bridge reports once the dropper is gone and
#: the late client is in: the viewer's three and the late client's one, on three topics
SETTLED = (4, 3)


def _bridge_states(cap, after_ns: int = 0) -> list[tuple[int, int]]:
    """(client_subscriptions, subscribed) of each bridge status a client received on
    /diagnostics with a stamp after ``after_ns`` [ns, wall clock]."""
    out = []
    for _t, raw in cap.messages.get("/diagnostics", ()):
        msg = _decode(raw, "diagnostic_msgs/msg/DiagnosticArray")
        for st in msg.status:
            if "foxglove_bridge" in st.name and _stamp(msg) > after_ns:
                v = {kv.key: kv.value for kv in st.values}
                out.append((int(v["client_subscriptions"]), int(v["subscribed"])))
    return out


class _Until:
    """A ``stop`` for :func:`capture` that is set once ``cond()`` holds (polled)."""

    def __init__(self, cond) -> None:
        self.is_set = cond


def _clients(url: str, result: dict, done: threading.Event) -> None:
    """The clients, on one event loop (run in a thread while the drive goes on): the viewer
    and the junk sender from the start; the one that vanishes, once it has had 50 states;
    then the late one. ``done`` is set once the viewer and the late client have had their
    goals and the bridge reported the late client in and the dropper gone: the fixture then
    stops the run. Nothing here waits on a clock but the drive's own end (a deadline)."""
    async def junk(ws):
        await ws.send("garbage{")                                  # not JSON
        await ws.send(b"\x07\x00\x01")                             # unknown binary opcode
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 99, "channelId": 123456}]}))                    # no such channel
        # try to command the seat: advertise /seat/actuator_cmd and publish on it
        await ws.send(json.dumps({"op": "advertise", "channels": [{
            "id": 1, "topic": "/seat/actuator_cmd", "encoding": "cdr",
            "schemaName": "geometry_msgs/msg/Vector3Stamped"}]}))
        await ws.send(b"\x01" + (1).to_bytes(4, "little") + bytes(40))

    async def old_protocol():
        import websockets
        try:
            async with websockets.connect(url, subprotocols=["foxglove.websocket.v1"]):
                return "accepted"
        except websockets.InvalidStatus as exc:
            return exc.response.status_code

    t0 = time.monotonic()
    errors: list[str] = result.setdefault("errors", [])
    caps = {name: LiveCapture() for name in ("viewer", "junk", "dropper", "late")}
    result.update(caps)

    async def named(name, coro):
        try:
            return await coro
        except Exception as exc:  # noqa: BLE001  (reported by the tests)
            errors.append(f"client {name!r} failed {time.monotonic() - t0:.1f} s after the "
                          f"live view's URL was printed: {exc!r}")

    def junk_answered() -> bool:        # an error status for each of its 4 bad frames
        return sum(1 for st in caps["junk"].statuses if st["level"] == 2) >= 4

    def settled(viewer, late) -> bool:
        if any(len(viewer.messages.get(t, ())) < n for t, n in VIEWER_GOAL.items()):
            return False
        imu = late.messages.get("/seat/imu", ())
        return len(imu) >= LATE_GOAL and SETTLED in _bridge_states(viewer, imu[LATE_GOAL - 1][0])

    async def main():
        result["old_protocol"] = await named("old_protocol", old_protocol())
        tasks = [asyncio.create_task(named("viewer", capture(url, VIEWED, out=caps["viewer"]))),
                 asyncio.create_task(named("junk", capture(url, ["/seat/imu"], on_open=junk,
                                                           stop=_Until(junk_answered),
                                                           out=caps["junk"])))]
        await named("dropper", capture(url, None, vanish_after=("/seat/state", 50),
                                       out=caps["dropper"]))
        await tasks[1]
        # (if the dropper never had its 50 states, the drive is over and no server is left
        # to join: the vanishing test says so)
        if len(caps["dropper"].messages.get("/seat/state", ())) >= 50:
            tasks.append(asyncio.create_task(named("late", capture(url, ["/seat/imu"],
                                                                   out=caps["late"]))))
            while not all(t.done() for t in tasks):
                if settled(caps["viewer"], caps["late"]):
                    result["settled_after_s"] = time.monotonic() - t0
                    done.set()
                    break
                await asyncio.sleep(0.1)
        await asyncio.gather(*tasks)       # they end when the server closes

    try:
        asyncio.run(main())
    finally:
        done.set()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    import signal
    run_dir = tmp_path_factory.mktemp("live") / "run"
    p = subprocess.Popen([sys.executable, "-m", "seatstack.cli", "run", "--live",
                          "--live-port", "0", "--quiet", "--no-offline", "--seed", "4",
                          "--duration", str(DRIVE_S), "--bag", str(run_dir)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=dict(os.environ))
    lines: list[str] = []
    url = None
    for line in p.stdout:
        lines.append(line)
        m = re.search(r"live view: (ws://127\.0\.0\.1:\d+)", line)
        if m:
            url = m.group(1)
            break
    assert url, "".join(lines)
    result: dict = {}
    done = threading.Event()
    t = threading.Thread(target=_clients, args=(url, result, done))
    t.start()
    rest = threading.Thread(target=lambda: lines.append(p.stdout.read()))
    rest.start()
    done.wait(timeout=DRIVE_S + 300)
    if p.poll() is None:
        p.send_signal(signal.SIGINT)        # Ctrl-C: the launcher stops the graph cleanly
    p.wait(timeout=120)
    rest.join(timeout=60)
    t.join(timeout=60)
    assert not t.is_alive()
    if result["errors"]:          # what the bridge said, for the report
        log = run_dir / "logs" / "foxglove_bridge.log"
        text = log.read_text(errors="replace")[-3000:] if log.exists() else "-"
        result["errors"].append(f"bridge log:\n{text}")
    from seat_analysis.extract import load_run
    return dict(run_dir=run_dir, code=p.returncode, output="".join(lines),
                run=load_run(run_dir), **result)


def _bag(run_dir, topics):
    """{topic: [(deserialized msg)]} from the graph bag, by rosbags (independent reader)."""
    from rosbags.highlevel import AnyReader
    out: dict[str, list] = {t: [] for t in topics}
    schemas = {}
    with AnyReader([run_dir / "graph"]) as ar:
        conns = [c for c in ar.connections if c.topic in topics]
        for c in conns:
            schemas[c.topic] = c.msgdef.data
        for c, _t, raw in ar.messages(connections=conns):
            out[c.topic].append(ar.deserialize(raw, c.msgtype))
    return out, schemas


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _decode(raw: bytes, msgtype: str):
    return _typestore().deserialize_cdr(raw, msgtype)


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_the_graph_drives_and_stops_cleanly_with_the_clients(live):
    assert live["errors"] == [], "\n".join(live["errors"])
    assert "settled_after_s" in live, "the clients' goals were not met within the drive"
    # stopped mid-drive by the fixture's Ctrl-C, cleanly: exit 130, every node down without
    # a traceback, both bags closed (rosbags reads them below and in the other tests)
    assert live["code"] == 130, live["output"][-3000:]
    assert "Traceback" not in live["output"], live["output"][-3000:]
    for log in sorted((live["run_dir"] / "logs").glob("*.log")):
        assert "Traceback" not in log.read_text(errors="replace"), log.name
    sim = live["run"].last_diagnostic("seat_sim")["values"]
    assert 0 < int(sim["steps"]) < DRIVE_S * 1000
    assert int(sim["cmd_received"]) > 0              # the controller drove the plant


def test_a_viewer_receives_what_the_bag_holds(live):
    viewer = live["viewer"]
    bag, schemas = _bag(live["run_dir"], VIEWED)
    # every channel carries the bag's own schema, as cdr
    for topic in VIEWED:
        ch = viewer.channels[topic]
        assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
        assert ch["schema"] == schemas[topic]
    # the seat accelerometer: every live sample is the bag's sample of the same stamp
    by_stamp = {_stamp(m): m.linear_acceleration.z for m in bag["/seat/imu"]}
    live_imu = [_decode(raw, "sensor_msgs/msg/Imu") for _t, raw in viewer.messages["/seat/imu"]]
    stamps = np.array([_stamp(m) for m in live_imu])
    assert len(live_imu) >= VIEWER_GOAL["/seat/imu"]
    assert np.all(np.diff(stamps) > 0)                      # in order, no duplicates
    assert [m.linear_acceleration.z for m in live_imu] == [by_stamp[s] for s in stamps]
    # decimated to 100 Hz: the bridge takes at most one sample per 10 ms period
    assert len(live_imu) < len(bag["/seat/imu"]) / 3
    # the 10 Hz metric, forwarded message by message (best effort: one may be lost under
    # load, none invented): the live values are the bag's, in the bag's order
    live_aw = [_decode(raw, "std_msgs/msg/Float64").data
               for _t, raw in viewer.messages["/comfort/aw_rms"]]
    bag_aw = iter(m.data for m in bag["/comfort/aw_rms"])
    assert len(live_aw) >= VIEWER_GOAL["/comfort/aw_rms"]
    assert all(any(v == b for b in bag_aw) for v in live_aw)      # an ordered subsequence


def test_malformed_client_messages_get_protocol_errors_and_the_server_stays_up(live):
    errors = [s for s in live["junk"].statuses if s["level"] == 2]
    texts = " | ".join(s["message"] for s in errors)
    assert "Invalid message" in texts and "opcode" in texts, texts
    assert len(errors) >= 4, texts          # JSON, opcode, publish without advertise, ...
    # a client that connects afterwards is served
    assert live["late"].server_info.get("name") == "seatstack", "the late client never joined"
    assert len(live["late"].messages["/seat/imu"]) >= LATE_GOAL


def test_only_the_current_protocol_is_spoken(live):
    assert live["viewer"].server_info["name"] == "seatstack"      # foxglove.sdk.v1
    assert live["old_protocol"] == 400                             # foxglove.websocket.v1 only


def test_the_bridge_is_read_only(live):
    junk = live["junk"]
    assert junk.server_info["capabilities"] == []           # no clientPublish, params, services
    assert any("clientPublish" in s["message"] for s in junk.statuses), junk.statuses
    run = live["run"]
    from seat_common.interfaces import APPLIED_CONFLICT
    sim = run.last_diagnostic("seat_sim")["values"]
    assert int(sim["cmd_conflicts"]) == 0
    assert not np.any(run.applied_why == APPLIED_CONFLICT)


def test_a_client_that_vanishes_mid_stream_leaves_the_graph_unaffected(live):
    dropper = live["dropper"]
    got = {t: len(m) for t, m in dropper.messages.items()}
    assert got.get("/seat/state", 0) >= 50, got                 # it vanished while data flowed
    # the server dropped it: its client subscriptions (one per channel it saw, /seat/state
    # among them, which nobody else watches) closed, and the bridge destroyed the ROS
    # subscriptions no one watched any more. Its own statuses, as the viewer received them
    # (decoded by rosbags' typestore), once the late client (which joined after the dropper
    # left) had its messages: the viewer's three client subscriptions and the late client's
    # one, on three topics (no /seat/state). (Not from the bag: the run is stopped right
    # after that status, and the recorder need not have written it yet.)
    joined_ns = live["late"].messages["/seat/imu"][LATE_GOAL - 1][0]
    states = _bridge_states(live["viewer"], joined_ns)
    assert SETTLED in states, states
    # the bridge served on (the late client, test above); its log shows no error
    log = (live["run_dir"] / "logs" / "foxglove_bridge.log").read_text()
    for bad in ("ERROR", "Traceback", "Callback failed"):
        assert bad not in log, log
    assert "Foxglove WebSocket server on" in (live["run_dir"] / "logs" /
                                              "foxglove_bridge.log").read_text()


def test_a_port_in_use_is_a_one_line_error(procs):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = procs.python("-m", "seat_telemetry.nodes.bridge_node", "--ros-args", "-p",
                         f"port:={port}")
        _out, err = p.communicate(timeout=120)
    assert p.returncode == 2
    assert err.strip().splitlines() == [
        f"ERROR: foxglove_bridge: cannot serve on ws://127.0.0.1:{port}: FoxgloveError: "
        "Failed to bind port: Address already in use (os error 98)"], err


def test_top_attaches_to_a_running_graph(tmp_path, procs):
    """``seatstack top --once --json`` against a graph started by another process: every
    node, and rates that are the counters of the same two statuses in the run's bag over
    their stamps (read back by rosbags)."""
    import time
    run_dir = tmp_path / "run"
    graph = procs.python("-m", "seatstack.cli", "run", "--quiet", "--no-offline",
                         "--duration", "60", "--bag", str(run_dir))
    log = run_dir / "logs" / "seat_sim.log"
    deadline = time.monotonic() + 240
    while not (log.exists() and b"graph complete: stepping" in log.read_bytes()):
        assert graph.poll() is None and time.monotonic() < deadline, graph.communicate()
        time.sleep(0.2)
    time.sleep(1.0)
    top = subprocess.run([sys.executable, "-m", "seatstack.cli", "top", "--once", "--json"],
                         capture_output=True, text=True, timeout=120, env=dict(os.environ))
    graph.send_signal(2)                                   # Ctrl-C: the bag is closed
    graph.communicate(timeout=120)
    assert top.returncode == 0, top.stderr
    snap = json.loads(top.stdout)
    assert set(snap["nodes"]) == {"/seat_sim", "/lqr_controller", "/comfort_monitor",
                                  "/road_profile", "/recorder"}
    assert snap["plant"] == "seat_sim" and snap["plant_state"] == "active"
    assert snap["total_s"] == 60.0 and 0 < snap["drive_s"] < 60.0
    # the rates: (counter2 - counter1) / (stamp2 - stamp1) of the bag's own statuses
    from rosbags.highlevel import AnyReader
    statuses = {}
    with AnyReader([run_dir / "graph"]) as ar:
        conns = [c for c in ar.connections if c.topic == "/diagnostics"]
        for c, _t, raw in ar.messages(connections=conns):
            m = ar.deserialize(raw, c.msgtype)
            stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            for st in m.status:
                statuses[(st.hardware_id, stamp)] = {kv.key: kv.value for kv in st.values}
    for node, key, figure in (("/seat_sim", "published", "state_rate_hz"),
                              ("/lqr_controller", "commands", "command_rate_hz")):
        n = snap["nodes"][node]
        a, b = statuses[(node, n["prev_stamp_s"])], statuses[(node, n["stamp_s"])]
        rate = (float(b[key]) - float(a[key])) / (n["stamp_s"] - n["prev_stamp_s"])
        assert snap[figure] == pytest.approx(rate, rel=1e-12)
        assert rate > 0
    sim = statuses[("/seat_sim", snap["nodes"]["/seat_sim"]["stamp_s"])]
    assert snap["held_fraction"] == pytest.approx(int(sim["missed_steps"]) / int(sim["steps"]))


def test_top_without_a_graph_is_a_one_line_error():
    domain = (int(os.environ["ROS_DOMAIN_ID"]) + 37) % 100 + 1   # nobody's graph
    p = subprocess.run([sys.executable, "-m", "seatstack.cli", "top", "--once", "--timeout",
                        "3", "--domain-id", str(domain)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"ERROR: no /diagnostics from any node within 3 s on ROS_DOMAIN_ID={domain}: is a "
        "graph running there (--domain-id, --namespace, --network)?"]


def test_the_shipped_layout_finds_its_topics_live_as_in_the_bag(live):
    """The Foxglove layout names topics and message paths; live, each topic the bag holds
    is advertised with the bag's own schema, so the layout's panels resolve the same way."""
    from pathlib import Path
    layout = (Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "seatstack" /
              "foxglove" / "seatstack_layout.json").read_text()
    topics = set(re.findall(r'"(/[a-z_]+/[a-z_]+)[.\[{"]', layout))
    assert {"/seat/imu", "/seat/state", "/seat/actuator_cmd", "/comfort/aw_rms"} <= topics
    from rosbags.highlevel import AnyReader
    with AnyReader([live["run_dir"] / "graph"]) as ar:
        in_bag = {c.topic: (c.msgtype, c.msgdef.data) for c in ar.connections}
    channels = live["viewer"].channels
    for topic in sorted(topics & set(in_bag)):
        ch = channels[topic]
        assert (ch["schemaName"], ch["schema"]) == in_bag[topic], topic

"""Kills on the CAN bus: the driver node, the hub (the wire) and the emulated drive, each
SIGKILLed mid-drive while the drive applies torque (real processes; a small answering node
in this test stands in for the controller: it answers every state with u = 0.3).

* driver killed: the drive's own heartbeat consumer (0x1016) stops the torque within its
  consumer time, by its own record; it stays in QUICK STOP;
* hub killed: both ends lose the bus; the drive disables (its record) and exits 4, the
  driver says so in one line and exits 1: no process left;
* drive killed: the driver loses the drive's heartbeat, counts it, commands zero torque and
  reports ERROR; it ends cleanly when stopped.
"""
from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

#: the drive's consumer time of the host's heartbeat and the host's of the drive's [ms]:
#: wider than the default 100 ms, so that a loaded test machine does not trip it by itself
#: (250 ms did, once, during the bring-up beside a full suite: EMCY 0x8130, no enable)
CONSUMER_MS = 1000


def _wait_log(path: Path, pattern: str, proc, limit_s: float = 60.0) -> re.Match:
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        m = re.search(pattern, path.read_text(errors="replace")) if path.exists() else None
        if m:
            return m
        assert proc.poll() is None, f"{path.name}: exited {proc.returncode}: " + \
            path.read_text(errors="replace")[-1500:]
        time.sleep(0.05)
    raise AssertionError(f"{pattern!r} not in {path}: " + path.read_text(errors="replace")[-1500:])


class _Answerer:
    """Answers every /seat/state with u (a stand-in controller, real rclpy)."""

    def __init__(self, u: float) -> None:
        import rclpy
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        from seat_common.interfaces import CONTROL_PUB, CONTROL_SUB, FRAME_SEAT, TOPICS
        from seat_common.node import qos_profile
        self.ctx = rclpy.Context()
        rclpy.init(args=[], context=self.ctx)
        self.node = rclpy.create_node("answerer", context=self.ctx)
        pub = self.node.create_publisher(Vector3Stamped, TOPICS.command,
                                         qos_profile(CONTROL_PUB))
        msg = Vector3Stamped()
        msg.header.frame_id = FRAME_SEAT
        msg.vector.z = u
        self.answered = 0

        def on_state(s: JointState) -> None:
            msg.header.stamp = s.header.stamp
            pub.publish(msg)
            self.answered += 1
        self.node.create_subscription(JointState, TOPICS.state, on_state,
                                      qos_profile(CONTROL_SUB))
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.ex.shutdown(timeout_sec=2)
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture
def bus(tmp_path, procs):
    """Hub, drive and driver node running with torque applied: ``(dict of Popen, paths)``."""
    logs = {n: tmp_path / f"{n}.log" for n in ("hub", "drive", "driver")}
    fh = {n: open(p, "w") for n, p in logs.items()}
    hub = procs.python("-m", "seat_canopen.hub", "--log", str(tmp_path / "bus.asc"),
                       stdout=fh["hub"], stderr=fh["hub"])
    port = _wait_log(logs["hub"], r"socketcand tcp [\d.]+:(\d+)", hub).group(1)
    opts = f"host=127.0.0.1,port={port},tcp_tune=true"
    drive = procs.python("-m", "seat_canopen.drive", "--bus-options", opts, "--record",
                         str(tmp_path / "drive.json"), stdout=fh["drive"], stderr=fh["drive"])
    _wait_log(logs["drive"], r"drive: ready", drive, 120)
    ans = _Answerer(0.3)
    driver = procs.python("-m", "seat_canopen.nodes.canopen_driver_node", "--ros-args",
                          "-p", f"bus_options:={opts}", "-p", "min_subscribers:=0",
                          "-p", f"consumer_ms:={CONSUMER_MS}",
                          "-p", f"drive_timeout_ms:={CONSUMER_MS}",
                          stdout=fh["driver"], stderr=fh["driver"])
    p = {"hub": hub, "drive": drive, "driver": driver}
    try:
        _wait_log(logs["driver"], r"graph complete: stepping", driver, 120)
        end = time.monotonic() + 30
        while ans.answered < 500:
            assert time.monotonic() < end, "the answering node got no states"
            time.sleep(0.05)
        yield p, logs, tmp_path
    finally:
        ans.close()
        for f in fh.values():
            f.close()


def _record(tmp_path: Path, proc, timeout_s: float = 10.0) -> dict:
    """The drive's record (SIGTERM: it writes it at exit)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    proc.wait(timeout_s)
    return json.loads((tmp_path / "drive.json").read_text())


def test_killing_the_driver_stops_the_torque_by_the_drives_own_watchdog(bus):
    p, logs, tmp = bus
    t_kill = time.time()
    os.kill(p["driver"].pid, signal.SIGKILL)
    p["driver"].wait(5)
    _wait_log(logs["drive"], r"heartbeat lost", p["drive"], 5)
    rec = _record(tmp, p["drive"])
    trip = next(e for e in rec["events"] if e["kind"] == "heartbeat lost")
    # by design, from the drive's own record: it trips on a heartbeat older than its consumer
    # time, and applies no torque from that step on. When it tripped is the scheduler's: a
    # driver starved for the consumer time trips it before the kill (seen under load, 0.9 s
    # before); a figure, printed
    print(f"\nheartbeat trip {trip['t_s'] - t_kill:+.3f} s after the kill, silent "
          f"{trip['age_s'] * 1e3:.1f} ms (consumer time {CONSUMER_MS} ms)")
    assert trip["age_s"] > CONSUMER_MS * 1e-3
    assert any(abs(u) > 0.1 for u in rec["u"][:trip["k"]]), "torque before the kill"
    assert all(u == 0.0 for u in rec["u"][trip["k"]:])
    assert rec["counters"]["heartbeat_trips"] == 1 and rec["counters"]["state"] == \
        "QUICK STOP ACTIVE"


def test_killing_the_hub_ends_both_ends_with_no_process_left(bus):
    p, logs, tmp = bus
    os.kill(p["hub"].pid, signal.SIGKILL)
    assert p["drive"].wait(10) == 4
    assert p["driver"].wait(20) == 1
    rec = json.loads((tmp / "drive.json").read_text())
    lost = next(e for e in rec["events"] if e["kind"] == "bus lost")
    assert all(u == 0.0 for u in rec["u"][lost["k"]:])
    assert rec["counters"]["state"] == "SWITCH ON DISABLED"
    errors = [ln for ln in logs["driver"].read_text().splitlines() if "[ERROR]" in ln]
    assert any("drive 3: bus lost" in ln for ln in errors), errors


def test_killing_the_drive_makes_the_driver_passive_and_it_stops_cleanly(bus):
    p, logs, _tmp = bus
    os.kill(p["drive"].pid, signal.SIGKILL)
    m = _wait_log(logs["driver"], r"heartbeat of drive 3 lost for (\d+) ms: commanding zero "
                                  r"torque", p["driver"], 5)
    # by design it waits out the consumer time; how much longer is the scheduler's (printed)
    print(f"\ndriver: drive's heartbeat lost for {m.group(1)} ms (consumer {CONSUMER_MS} ms)")
    assert int(m.group(1)) >= CONSUMER_MS
    p["driver"].send_signal(signal.SIGINT)
    assert p["driver"].wait(20) == 0
    assert "drive_heartbeat_lost=1" in logs["driver"].read_text()

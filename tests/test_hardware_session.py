"""The driver's link state machine without ROS (seat_hardware.session): a real UDP socket
pair, a device side written here with the protocol module, and a recording port in place of
the node. Each test drives the session by hand (no threads) and checks what it sent on the
wire and what it asked the node to publish."""
from __future__ import annotations

import time

import pytest

from seat_common.interfaces import (APPLIED_FRESH, APPLIED_HELD, APPLIED_INACTIVE,
                                    APPLIED_PASSIVE, CMD_NOTICE_PASSIVE)
from seat_hardware.protocol import (CMD_PASSIVE, CommandMode, Flag, FrameType, Measurement,
                                    Status, pack)
from seat_hardware.session import ERROR, SESSION_PARAMS, HostSession, LinkQuality
from seat_hardware.transport import UdpTransport
from seat_sim.params import TABLE1

DT_NS = 1_000_000


def _cfg(**over) -> dict:
    cfg = {s.name: s.default for s in SESSION_PARAMS}
    cfg.update(freeze_gc=False, wait_for_graph_s=5.0)
    cfg.update(over)
    return cfg


class Port:
    """The node's side, recorded."""

    def __init__(self) -> None:
        self.samples, self.applied, self.reports, self.infos = [], [], [], []
        self.emulated = None
        self.clock_ns = 5_000_000_000

    def now_ns(self):
        return self.clock_ns

    def publish_sample(self, k, stamp_ns, m):
        self.samples.append((k, stamp_ns, m))

    def publish_applied(self, stamp_ns, why, age, u):
        self.applied.append((stamp_ns, why, age, u))

    def report(self, level, msg):
        self.reports.append((level, msg))

    def info(self, msg):
        self.infos.append(msg)

    def error(self, msg):
        self.infos.append(msg)

    def device_found(self, emulated):
        self.emulated = emulated

    def graph_ready(self):
        return True

    def flush_readers(self, timeout_s):
        return False


class Device:
    """A device end: a UDP socket that answers the session's host socket."""

    def __init__(self) -> None:
        self.link = UdpTransport(("127.0.0.1", 0), learn_peer=True)
        self.seq = 0

    def send(self, payload) -> None:
        assert self.link.send(pack(payload, self.seq, 0))
        self.seq = (self.seq + 1) & 0xFFFF

    def frames(self, n: int = 1, timeout_s: float = 2.0):
        got, end = [], time.monotonic() + timeout_s
        while len(got) < n and time.monotonic() < end:
            got += self.link.recv(0.05)
        return got

    def status(self, flags=int(Flag.RUNNING | Flag.EMULATED), period_ns=DT_NS):
        self.send(Status(0, period_ns, flags))

    def meas(self, k, flags=int(Flag.RUNNING | Flag.ACTIVE), u=0.0):
        self.send(Measurement(k, flags, 0, 9.8, 9.8, 0.0, 0.0, u))


@pytest.fixture
def pair():
    dev = Device()
    port = Port()
    s = HostSession(_cfg(port=dev.link.local[1]), port)
    s.open()
    yield s, dev, port
    s.close()
    dev.link.close()


def _receive(s, until, timeout_s=2.0):
    end = time.monotonic() + timeout_s
    while not until() and time.monotonic() < end:
        s.receive(0.02)
    assert until()


def _started(s, dev, port):
    """Heartbeat -> device found -> active -> HOST_READY -> sample 0 published."""
    s.heartbeat()
    hb = dev.frames(1)[0]
    assert hb.type is FrameType.STATUS and not hb.payload.flags & Flag.HOST_READY
    dev.status()
    _receive(s, lambda: s.dev is not None)
    assert port.emulated is True
    s.active, s.active_since = True, time.monotonic()
    s.ready = True
    s.heartbeat()
    assert dev.frames(1)[0].payload.flags & Flag.HOST_READY
    dev.meas(0)
    _receive(s, lambda: s.k == 0)


def test_bad_parameters_are_refused_in_one_line():
    with pytest.raises(ValueError, match="parameter device must name the serial device"):
        HostSession(_cfg(transport="serial"), Port())
    with pytest.raises(ValueError, match="parameter force_limit_n must be <= ka"):
        HostSession(_cfg(force_limit_n=TABLE1.ka + 1.0), Port())


def test_a_measurement_before_host_ready_is_not_published(pair):
    s, dev, port = pair
    s.heartbeat()
    dev.frames(1)
    dev.status()
    dev.meas(7)
    _receive(s, lambda: s.dev is not None)
    s.receive(0.1)
    assert port.samples == [] and s.k == -1


def test_samples_are_stamped_on_the_device_grid_and_answered_by_stamp(pair):
    s, dev, port = pair
    _started(s, dev, port)
    k0, stamp0, _m = port.samples[0]
    assert (k0, stamp0) == (0, port.clock_ns)       # t0 = the node clock at sample 0
    for k in (1, 2, 4):                              # sample 3 lost on the link
        dev.meas(k)
    _receive(s, lambda: s.k == 4)
    assert [(k, st - stamp0) for k, st, _ in port.samples] == [
        (0, 0), (1, DT_NS), (2, 2 * DT_NS), (4, 4 * DT_NS)]
    assert s.c["sample_gaps"] == 1
    # a command stamped with sample 4's stamp answers sample 4: F = k_a u goes out
    v = s.offer(stamp0 + 4 * DT_NS, "seat_link", 0.0, 0.25, time.time_ns())
    assert v == (4, 0.25)
    s.forward(*v)
    f = [f for f in dev.frames(1) if f.type is FrameType.COMMAND][0].payload
    assert (f.ref_sample, f.mode, f.flags) == (4, CommandMode.FORCE_N, 0)
    assert f.value == pytest.approx(0.25 * TABLE1.ka, rel=1e-6)
    # not on the grid, another frame, a passive notice: refused and counted
    assert s.offer(stamp0 + 4 * DT_NS + 1, "seat_link", 0.0, 0.3, 0) is None
    assert s.offer(stamp0 + 4 * DT_NS, "other", 0.0, 0.3, 0) is None
    assert s.offer(stamp0 + 4 * DT_NS, "seat_link", CMD_NOTICE_PASSIVE, 0.3, 0) is None
    assert s.rules.counters["cmd_foreign"] == 1 and s.c["cmd_frame"] == 1
    # the record of each step: fresh when the newest sent command answers it
    dev.meas(5)
    _receive(s, lambda: s.k == 5)
    assert port.applied[-1][:3] == (stamp0 + 4 * DT_NS, APPLIED_FRESH, 0)
    dev.meas(6)
    _receive(s, lambda: s.k == 6)
    assert port.applied[-1][:3] == (stamp0 + 5 * DT_NS, APPLIED_HELD, 1)
    dev.meas(7, flags=int(Flag.RUNNING | Flag.WATCHDOG))
    _receive(s, lambda: s.k == 7)
    assert port.applied[-1][1] == APPLIED_PASSIVE
    assert any(lvl == ERROR and "hardware watchdog" in m for lvl, m in port.reports)


def test_force_setpoints_are_limited(pair):
    s, dev, port = pair
    s.cfg["force_limit_n"] = 100.0
    _started(s, dev, port)
    s.forward(0, -1.0)
    f = [f for f in dev.frames(1) if f.type is FrameType.COMMAND][0].payload
    assert f.value == pytest.approx(-100.0) and s.c["force_limited"] == 1


def test_a_stale_command_commands_passive_with_every_sample(pair):
    s, dev, port = pair
    _started(s, dev, port)
    n = s.timeout_steps
    for k in range(1, n + 3):
        dev.meas(k)
    _receive(s, lambda: s.k == n + 2)
    cmds = [f.payload for f in dev.frames(3) if f.type is FrameType.COMMAND]
    assert cmds and all(c.flags & CMD_PASSIVE for c in cmds)
    assert s.stale and s.c["stale_events"] == 1
    assert [m for lvl, m in port.reports if m.startswith("stale command")]


def test_a_device_restart_keeps_the_stamps_increasing(pair):
    s, dev, port = pair
    _started(s, dev, port)
    dev.meas(5000)
    _receive(s, lambda: s.k == 5000)
    dev.meas(10)                       # 4990 back: the device restarted
    _receive(s, lambda: s.k == 10)
    dev.meas(9)                        # 1 back: a stale sample, dropped
    s.receive(0.1)
    stamps = [st for _k, st, _m in port.samples]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert s.c["device_restarts"] == 1 and s.c["stale_samples"] == 1


def test_a_period_mismatch_ends_the_drive_with_exit_code_2(pair):
    s, dev, port = pair
    s.heartbeat()
    dev.frames(1)
    dev.status(period_ns=2 * DT_NS)
    _receive(s, lambda: s.done)
    assert s.exit_code == 2 and "samples every 2000000 ns" in port.reports[-1][1]


def test_a_lost_link_and_a_faulty_link_command_passive(pair):
    s, dev, port = pair
    _started(s, dev, port)
    s.last_meas = time.monotonic() - 1.0
    s.check_link(time.monotonic())
    assert s.link_lost and s.c["link_lost_events"] == 1
    cmd = [f.payload for f in dev.frames(2) if f.type is FrameType.COMMAND][-1]
    assert cmd.flags & CMD_PASSIVE
    level, msg = s.health("active")
    assert level == ERROR and msg.startswith("link lost")
    # a gap of 20 frames in the sequence numbers: over 5 % of the 200-frame window
    dev.seq += 20
    dev.meas(1)
    _receive(s, lambda: s.k == 1)
    s.check_link(time.monotonic())
    assert s.link_fault and "20 lost" in s.health("active")[1]
    s.forward(1, 0.5)
    assert s.c["cmd_withheld"] == 1          # a faulty link sends no command


def test_deactivated_every_sample_is_answered_passive_and_recorded_inactive(pair):
    s, dev, port = pair
    _started(s, dev, port)
    s.deactivate()
    dev.meas(1)
    _receive(s, lambda: s.k == 1)
    assert port.applied[-1][1] == APPLIED_INACTIVE
    cmds = [f.payload for f in dev.frames(2) if f.type is FrameType.COMMAND]
    assert cmds and all(c.flags & CMD_PASSIVE for c in cmds)
    s.forward(1, 0.5)
    assert s.c["cmd_inactive"] == 1


def test_link_quality_window_counts_and_clears():
    q = LinkQuality(100, 0.05)
    assert (q.fault_on, q.fault_off) == (5, 2)
    q.push(1, 3)
    q.push(2, 2)
    assert q.bad == 5 and q.text().startswith("3 corrupt (CRC/format), 2 lost, 0 reordered")
    q.push(0, 97)                     # the window slides over the first 2 bad frames
    assert q.bad == 3
    q.push(0, 3)
    assert q.bad == 0

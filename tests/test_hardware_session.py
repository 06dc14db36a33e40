"""The driver's link state machine without ROS (seat_hardware.session): a real UDP socket
pair, a device side written here with the protocol module, and a recording port in place of
the node. Each test drives the session by hand (no threads) and checks what it sent on the
wire and what it asked the node to publish, in protocol version 1 (``insecure_link``) and
version 2 (the device end seals and checks with its own :class:`SecureLink`)."""
from __future__ import annotations

import time

import pytest

from seat_common.interfaces import (APPLIED_FRESH, APPLIED_HELD, APPLIED_INACTIVE,
                                    APPLIED_PASSIVE, CMD_NOTICE_PASSIVE)
from seat_hardware.protocol import (CMD_PASSIVE, VERSION_V1, VERSION_V2, CommandMode, Flag,
                                    FrameType, Measurement, Status, pack)
from seat_hardware.secure import DEVICE, Auth, KeyRing, SecureLink, write_key_file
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

    def warn(self, msg):
        self.infos.append("WARN " + msg)

    def device_found(self, emulated):
        self.emulated = emulated

    def graph_ready(self):
        return True

    def flush_readers(self, timeout_s):
        return False


class Device:
    """A device end: a UDP socket that answers the session's host socket; with ``sec`` it
    seals what it sends and keeps only the frames that pass its checks (``refused`` the
    others)."""

    def __init__(self, sec: SecureLink | None = None) -> None:
        self.sec = sec
        v = (VERSION_V1,) if sec is None else (VERSION_V2,)
        self.link = UdpTransport(("127.0.0.1", 0), learn_peer=True, versions=v)
        self.seq = 0
        self.refused = []

    def send(self, payload) -> None:
        assert self.link.send(pack(payload, self.seq, 0, self.sec))
        self.seq = (self.seq + 1) & 0xFFFF

    def frames(self, n: int = 1, timeout_s: float = 2.0):
        got, end = [], time.monotonic() + timeout_s
        while len(got) < n and time.monotonic() < end:
            for f in self.link.recv(0.05):
                r = self.sec.check(f) if self.sec is not None else Auth.OK
                (got if r is Auth.OK else self.refused).append(f)
        return got

    def status(self, flags=int(Flag.RUNNING | Flag.EMULATED), period_ns=DT_NS):
        ack = (self.sec.rx_fresh,) if self.sec is not None else ()
        self.send(Status(0, period_ns, flags, 0, *([0] * 13), *ack))

    def meas(self, k, flags=int(Flag.RUNNING | Flag.ACTIVE), u=0.0):
        self.send(Measurement(k, flags, 0, 9.8, 9.8, 0.0, 0.0, u))


@pytest.fixture(params=["v1", "v2"])
def pair(request, tmp_path):
    kf = tmp_path / "device.key"
    write_key_file(kf)
    v2 = request.param == "v2"
    dev = Device(SecureLink(KeyRing.from_file(kf), DEVICE) if v2 else None)
    port = Port()
    s = HostSession(_cfg(port=dev.link.local[1], insecure_link=not v2,
                         key_file=str(kf) if v2 else ""), port)
    s.open()
    yield s, dev, port
    s.close()
    dev.link.close()


def _receive(s, until, timeout_s=2.0):
    end = time.monotonic() + timeout_s
    while not until() and time.monotonic() < end:
        s.receive(0.02)
    assert until()


def _found(s, dev):
    """The host's first heartbeat reaches the device (version 2: it is refused, being of
    no challenge yet, and the device answers with its status)."""
    s.heartbeat()
    if dev.sec is None:
        hb = dev.frames(1)[0]
        assert hb.type is FrameType.STATUS and not hb.payload.flags & Flag.HOST_READY
    else:
        assert dev.frames(1, timeout_s=0.3) == [] and len(dev.refused) == 1
        assert dev.sec.replayed == 1 and dev.refused[0].sec.challenge == 0


def _started(s, dev, port):
    """Heartbeat -> device found -> active -> HOST_READY -> sample 0 published."""
    _found(s, dev)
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
    _found(s, dev)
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
    _found(s, dev)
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


def test_insecure_link_warns_at_start(pair):
    s, dev, port = pair
    warned = [m for m in port.infos if m.startswith("WARN insecure link: protocol version 1")]
    assert len(warned) == (1 if dev.sec is None else 0)
    assert s.values()["protocol_version"] == (VERSION_V1 if dev.sec is None else VERSION_V2)


def test_without_a_key_file_the_host_refuses_to_start_and_names_keygen():
    with pytest.raises(ValueError, match=r"parameter key_file is required.*seatstack keygen"):
        HostSession(_cfg(), Port())


@pytest.fixture
def v2(tmp_path):
    kf = tmp_path / "device.key"
    write_key_file(kf)
    dev = Device(SecureLink(KeyRing.from_file(kf), DEVICE))
    port = Port()
    s = HostSession(_cfg(port=dev.link.local[1], key_file=str(kf)), port)
    s.open()
    yield s, dev, port, tmp_path
    s.close()
    dev.link.close()


def test_v2_host_refuses_forged_and_replayed_measurements(v2):
    s, dev, port, tmp = v2
    _started(s, dev, port)
    # a forger with another key: the frame is intact (CRC) but not authentic
    kf2 = tmp / "other.key"
    write_key_file(kf2)
    forger = SecureLink(KeyRing.from_file(kf2), DEVICE, challenge=dev.sec.challenge)
    forger.tx_fresh = dev.sec.tx_fresh + 100
    dev.link.send(pack(Measurement(1, int(Flag.RUNNING | Flag.ACTIVE), 0, 99.0, 99.0, 0.0,
                                   0.0, 0.99), dev.seq, 0, forger))
    # a genuine frame, captured and sent again
    genuine = pack(Measurement(2, int(Flag.RUNNING | Flag.ACTIVE), 0, 9.8, 9.8, 0.0, 0.0,
                               0.1), dev.seq, 0, dev.sec)
    dev.link.send(genuine)
    dev.seq += 1
    _receive(s, lambda: s.k == 2)
    dev.link.send(genuine)
    s.receive(0.2)
    assert [k for k, _st, _m in port.samples] == [0, 2]
    assert all(m.seat_accel_m_s2 != 99.0 for _k, _st, m in port.samples)
    assert (s.sec.auth_failed, s.sec.replayed) == (1, 1)
    v = s.values()
    assert (v["auth_failed"], v["replayed"]) == (1, 1)
    assert s.health("active")[1] == "running; forged or replayed frames refused and counted"
    # the forged frame touched nothing: not even the link-quality window or the sequence
    assert s.quality.bad == 0 and s.seq.lost == 0


def test_v2_host_continues_its_counter_above_the_devices_ack(v2):
    """A second host of the same device challenge (the first one crashed): the device answers
    its first heartbeat with its status, whose ack_freshness the new host continues above,
    so its HOST_READY is fresh and accepted."""
    s, dev, port, _tmp = v2
    _started(s, dev, port)
    for _ in range(5):
        s.heartbeat()
    assert len(dev.frames(5)) == 5
    ack = dev.sec.rx_fresh
    # the first heartbeat (no challenge yet) was refused; in the challenge, the counter began
    # at the device's ack of 0: HOST_READY was value 1, then these 5
    assert ack == 6
    s2 = HostSession(dict(s.cfg), Port())
    s2.open()
    try:
        s2.heartbeat()                 # fresh value 1 of no challenge: refused, answered
        assert dev.frames(1, timeout_s=0.3) == []
        dev.status()
        _receive(s2, lambda: s2.dev is not None)
        assert s2.sec.challenge == dev.sec.challenge and s2.sec.tx_fresh == ack
        s2.ready = True
        s2.heartbeat()
        hb = dev.frames(1)[0]
        assert hb.payload.flags & Flag.HOST_READY and hb.sec.freshness == ack + 1
    finally:
        s2.close()


def test_v2_a_device_restart_is_a_new_session_learnt_after_a_lost_link(v2):
    """A device that restarts draws a new challenge: the host, locked to the old challenge,
    refuses its frames until the link counts as lost; then it learns the new challenge from
    the device's answer, and its HOST_READY of that challenge starts the device again."""
    s, dev, port, _tmp = v2
    _started(s, dev, port)
    old = dev.sec.challenge
    dev.sec = SecureLink(dev.sec.ring, DEVICE)            # the restart
    assert dev.sec.challenge != old
    dev.status()
    dev.meas(3)
    s.receive(0.2)
    assert s.sec.challenge == old and s.k == 0 and s.sec.replayed == 2
    s.last_meas = time.monotonic() - 1.0
    s.check_link(time.monotonic())                        # lost: commands passive
    assert s.link_lost and not s.sec.locked
    assert dev.frames(1, timeout_s=0.3) == []             # of the old challenge: refused
    dev.status()
    _receive(s, lambda: s.sec.challenge == dev.sec.challenge)
    s.heartbeat()
    hb = dev.frames(1)[0]
    assert hb.payload.flags & Flag.HOST_READY and hb.sec.challenge == dev.sec.challenge
    dev.meas(3)
    _receive(s, lambda: s.k == 3)
    assert s.sec.locked

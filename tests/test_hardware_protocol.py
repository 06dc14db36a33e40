"""The hardware frame protocol, its transports and the emulator process (no ROS).

Frames are packed and decoded for real, streams go through a real pty, datagrams through
real UDP sockets, and the emulator is a real ``python -m seat_hardware.emulator``
process driven by a small host written here with the same protocol module.
"""
from __future__ import annotations

import json
import math
import os
import re
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from seat_hardware.protocol import (
    CMD_PASSIVE, MAGIC, MAX_PAYLOAD, VERSION_V1, VERSION_V2, BadMagicError, Command,
    CommandMode, CrcError, Flag, FrameDecoder, FrameLengthError, FrameType, FrameValueError,
    Measurement, ProtocolError, SeqEvent, SequenceTracker, Status, TruncatedFrameError,
    UnknownFrameTypeError, VersionError, pack, seq_diff, unpack)
from seat_hardware.secure import DEVICE, HOST, Auth, KeyRing, SecureLink, write_key_file
from seat_hardware.transport import (FaultInjector, SerialTransport, UdpTransport,
                                         open_pty, parse_fault)

EMULATOR = [sys.executable, "-m", "seat_hardware.emulator"]

CMD = Command(123456789012, CommandMode.FORCE_N, -325.5, 0)
MEAS = Measurement(42, int(Flag.ACTIVE | Flag.RUNNING), 0, 9.81, 9.79, 0.0123, 150.25, 0.23)
MEAS_STATE = MEAS._replace(state=(0.001, -0.02, 0.0005, 0.01, 0.0002, -0.3, 150.25),
                           tyre_dyn_n=-1234.5)
STATUS = Status(7, 1_000_000, int(Flag.RUNNING), 1, *range(1, 14))


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _raw_frame(ftype: int, body: bytes, version: int = VERSION_V1, seq: int = 0) -> bytes:
    head = struct.pack("<HBBHHQ", MAGIC, version, ftype, len(body), seq, 5)
    return head + body + struct.pack("<I", zlib.crc32(head + body))


# ------------------------------------------------------------------------------ frames
@pytest.mark.parametrize("payload,size", [(CMD, 36), (MEAS, 52), (MEAS_STATE, 116),
                                          (STATUS, 88)])
def test_round_trip_every_frame_type(payload, size):
    data = pack(payload, 65535, 987654321)
    assert len(data) == size
    f = unpack(data)
    assert (f.seq, f.time_ns) == (65535, 987654321)
    assert f.type is {Command: FrameType.COMMAND, Measurement: FrameType.MEASUREMENT,
                      Status: FrameType.STATUS}[type(payload)]
    if isinstance(payload, Command):
        assert f.payload == payload._replace(value=_f32(payload.value))
    elif isinstance(payload, Measurement):
        expect = payload._replace(**{k: _f32(getattr(payload, k)) for k in (
            "seat_accel_m_s2", "body_accel_m_s2", "stroke_m", "actuator_force_n",
            "applied_u")})
        if payload.state is not None:
            # the emulator's plant state is float64: bit-exact
            expect = expect._replace(flags=payload.flags | Flag.EMULATED)
        assert f.payload == expect
    else:
        assert f.payload == payload


def test_layout_is_little_endian_and_crc32_is_zlibs():
    data = pack(CMD, 0x0102, 0x1122334455667788)
    assert data[:2] == b"\xa7\x5e" and data[2] == VERSION_V1 and data[3] == FrameType.COMMAND
    assert data[4:6] == b"\x10\x00" and data[6:8] == b"\x02\x01"
    assert data[8:16] == bytes.fromhex("8877665544332211")
    assert struct.unpack("<Q", data[16:24])[0] == CMD.ref_sample
    assert struct.unpack("<I", data[-4:])[0] == zlib.crc32(data[:-4])
    assert zlib.crc32(b"123456789") == 0xCBF43926     # CRC-32/ISO-HDLC check value


@pytest.mark.parametrize("payload", [CMD, MEAS_STATE, STATUS])
def test_every_single_bit_flip_is_detected(payload):
    data = pack(payload, 9, 1)
    for i in range(len(data)):
        for bit in range(8):
            bad = bytearray(data)
            bad[i] ^= 1 << bit
            with pytest.raises(ProtocolError) as exc:
                unpack(bytes(bad))
            if i in (0, 1):
                assert isinstance(exc.value, BadMagicError)
            elif i not in (4, 5):            # length bytes fail as length/truncation
                assert isinstance(exc.value, CrcError), (i, bit, exc.value)


def test_decode_errors_have_one_line_messages():
    data = pack(CMD, 1, 1)
    cases = [
        (data[:-1], TruncatedFrameError, r"^truncated frame: 35 of 36 bytes$"),
        (data[:5], TruncatedFrameError, r"^truncated frame: 5 bytes, a header alone is 16$"),
        (b"\x00" + data[1:], BadMagicError, r"^bad magic 0x5E00, expected 0x5EA7$"),
        (data + b"\x00", FrameLengthError, r"^1 trailing bytes after a 36-byte frame$"),
        (data[:-4] + b"\x00\x00\x00\x00", CrcError, r"^bad CRC 0x00000000, computed 0x"),
        (_raw_frame(1, data[16:32], version=3), VersionError,
         r"^protocol version 3, this host speaks 1$"),
        (_raw_frame(9, b"\x00" * 4), UnknownFrameTypeError, r"^unknown frame type 9$"),
        (_raw_frame(1, b"\x00" * 20), FrameLengthError,
         r"^command payload of 20 bytes, expected 16$"),
        (_raw_frame(2, b"\x00" * 96), FrameLengthError, r"EMULATED flag clear"),
        (struct.pack("<HBBHHQ", MAGIC, 1, 1, MAX_PAYLOAD + 1, 0, 0), FrameLengthError,
         r"^payload length 241 exceeds 240 bytes$"),
    ]
    for raw, cls, match in cases:
        with pytest.raises(cls, match=match) as exc:
            unpack(raw)
        assert isinstance(exc.value, ValueError) and "\n" not in str(exc.value)


def test_a_receiver_refuses_the_version_it_does_not_speak(tmp_path):
    """A version 2 frame to a version 1 receiver and the other way round: version errors
    (the CRC of both is intact), never taken for the other layout."""
    kf = tmp_path / "k"
    write_key_file(kf)
    v2 = pack(CMD, 1, 1, SecureLink(KeyRing.from_file(kf), HOST, challenge=5))
    assert len(v2) == 36 + 28 and v2[2] == VERSION_V2
    with pytest.raises(VersionError, match=r"^protocol version 2, this host speaks 1$"):
        unpack(v2)
    with pytest.raises(VersionError, match=r"^protocol version 1, this host speaks 2$"):
        unpack(pack(CMD, 1, 1), (VERSION_V2,))
    f = unpack(v2, (VERSION_V2,))
    assert f.payload == CMD._replace(value=_f32(CMD.value))
    assert (f.sec.challenge, f.sec.freshness) == (5, 1) and len(f.sec.mac) == 8
    assert f.sec.signed == v2[:-12]            # the MAC covers every byte before it


def test_values_that_cannot_be_packed_are_refused():
    with pytest.raises(FrameValueError, match="time_ns must be in"):
        pack(CMD, 0, -1)
    with pytest.raises(FrameValueError, match="command cannot be packed"):
        pack(CMD._replace(value=1e40), 0, 0)
    with pytest.raises(FrameValueError, match="command cannot be packed"):
        pack(CMD._replace(ref_sample=-1), 0, 0)
    with pytest.raises(TypeError, match="payload must be a Command"):
        pack("x", 0, 0)
    # NaN packs (a device must reject it, see the emulator test)
    assert math.isnan(unpack(pack(CMD._replace(value=math.nan), 0, 0)).payload.value)


# ------------------------------------------------------------------------------ sequence
def test_sequence_numbers_wrap_around_without_loss():
    t = SequenceTracker()
    events = [t.update(s)[0] for s in (65533, 65534, 65535, 0, 1, 2)]
    assert events[0] is SeqEvent.FIRST and set(events[1:]) == {SeqEvent.IN_ORDER}
    assert (t.lost, t.reordered, t.duplicates) == (0, 0, 0)
    assert seq_diff(0, 65535) == 1 and seq_diff(65535, 0) == -1 and seq_diff(5, 5) == 0


def test_drops_across_the_wrap_are_counted():
    t = SequenceTracker()
    t.update(65534)
    assert t.update(2) == (SeqEvent.GAP, 3)          # 65535, 0, 1 missing
    assert t.lost == 3


def test_reordering_and_duplicates_are_told_apart():
    t = SequenceTracker()
    for s in (10, 12):
        t.update(s)
    assert t.lost == 1
    assert t.update(11) == (SeqEvent.LATE, 0)        # the gap was a reorder, not a loss
    assert (t.lost, t.reordered) == (0, 1)
    assert t.update(11) == (SeqEvent.DUPLICATE, 0)
    assert t.update(12) == (SeqEvent.DUPLICATE, 0)
    assert t.duplicates == 2
    # reordered across the wrap
    t = SequenceTracker()
    for s in (65535, 1, 0):
        ev, _ = t.update(s)
    assert ev is SeqEvent.LATE and (t.lost, t.reordered) == (0, 1)


def test_a_sender_restart_is_a_resync_not_thousands_of_losses():
    t = SequenceTracker(max_gap=1000)
    for s in range(40000, 40010):
        t.update(s)
    assert t.update(3)[0] is SeqEvent.RESYNC
    assert t.update(4)[0] is SeqEvent.IN_ORDER
    assert (t.lost, t.resyncs) == (0, 1)


# ------------------------------------------------------------------------------ streams
def test_stream_resyncs_after_garbage_on_a_pty():
    """Frames through a real pty in raw mode, mixed with garbage, a false sync word and a
    corrupted frame, written in odd-sized pieces: every intact frame comes out, in order."""
    pty = open_pty()
    rx = SerialTransport(pty.path)
    tx = SerialTransport(fd=pty.master, configure=False)
    try:
        frames = [pack(Measurement(k, 0, 0, 9.8, 9.8, 0.0, float(k), 0.0), k, k)
                  for k in range(6)]
        corrupt = bytearray(frames[3])
        corrupt[20] ^= 0x10
        false_sync = b"\xa7\x5e\x01\x02\x30\x00"     # a magic followed by a bogus header
        stream = (b"\x00\xffnoise\xa7" + frames[0] + frames[1] + false_sync + frames[2]
                  + bytes(corrupt) + b"\xa7\x5e" + frames[4] + bytes(range(40)) + frames[5])
        rng = np.random.default_rng(1)
        i = 0
        got = []
        while i < len(stream):
            n = int(rng.integers(1, 23))
            assert tx.send_raw(stream[i:i + n])
            i += n
            got += rx.recv(0.2)
        deadline = time.monotonic() + 5
        while len(got) < 5 and time.monotonic() < deadline:
            got += rx.recv(0.1)
        assert [f.payload.sample for f in got] == [0, 1, 2, 4, 5]
        st = rx.stats
        assert st.crc_errors >= 1 and st.frames == 5 and st.garbage_bytes > 40
        assert rx.decoder.pending <= 1      # at most a byte that may start a magic
    finally:
        rx.close()
        tx.close()
        os.close(pty.slave)


def test_decoder_byte_by_byte_and_a_garbage_header_cannot_swallow_frames():
    d = FrameDecoder()
    frames = [pack(STATUS._replace(sample=k), k, 0) for k in range(4)]
    # a false magic announcing the longest payload right before real frames
    junk = struct.pack("<HBBHHQ", MAGIC, 1, 2, MAX_PAYLOAD, 0, 0)
    out = []
    for b in junk + b"".join(frames):
        out += d.feed(bytes([b]))
    assert [f.payload.sample for f in out] == [0, 1, 2, 3]
    assert d.counters.crc_errors == 1


def test_udp_transport_counts_malformed_datagrams():
    a = UdpTransport(("127.0.0.1", 0), learn_peer=True)
    b = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", a.local[1]))
    try:
        assert not a.send(pack(CMD, 0, 0))      # no peer learnt yet
        assert b.send(pack(CMD, 0, 0))
        assert b.send_raw(b"\x01\x02\x03")       # truncated
        bad = bytearray(pack(CMD, 1, 0))
        bad[-1] ^= 1
        assert b.send_raw(bytes(bad))            # CRC
        assert b.send(pack(STATUS, 2, 0))
        got = []
        deadline = time.monotonic() + 5
        while len(got) < 2 and time.monotonic() < deadline:
            got += a.recv(0.1)
        assert [f.type for f in got] == [FrameType.COMMAND, FrameType.STATUS]
        assert (a.stats.bad_frames, a.stats.crc_errors, a.stats.frames) == (1, 1, 2)
        assert a.peer == b.local                 # the device answers the host
        assert a.send(pack(MEAS, 0, 0))
        assert b.recv(2.0)[0].payload == unpack(pack(MEAS, 0, 0)).payload
    finally:
        a.close()
        b.close()


def test_fault_injector_and_its_spec():
    assert parse_fault("corrupt:0.3:1.5:2") == ("corrupt", 0.3, 1.5, 2.0)
    assert parse_fault("drop:1")[2:] == (0.0, math.inf)
    for bad, match in [("boom:1", "unknown kind 'boom'"), ("drop", "expected KIND:PROB"),
                       ("drop:2", r"probability must be in \[0, 1\]"),
                       ("drop:0.1:3:1", "need 0 <= START_S < END_S")]:
        with pytest.raises(ValueError, match=match):
            parse_fault(bad)

    class Sink:
        def __init__(self):
            self.sent = []

        def send(self, data):
            self.sent.append(data)
            return True

        def send_raw(self, data):
            return True

    sink = Sink()
    inj = FaultInjector(sink, [parse_fault("reorder:1:1:2")], seed=0)
    frames = [pack(STATUS._replace(sample=k), k, 0) for k in range(4)]
    inj.now_s = 0.5
    inj.send(frames[0])
    inj.now_s = 1.5
    inj.send(frames[1])          # held back ...
    inj.now_s = 2.5
    inj.send(frames[2])          # ... and sent after this one
    inj.send(frames[3])
    t = SequenceTracker()
    events = [t.update(unpack(d).seq)[0] for d in sink.sent]
    assert events == [SeqEvent.FIRST, SeqEvent.GAP, SeqEvent.LATE, SeqEvent.IN_ORDER]
    assert inj.injected["reorder"] == 1


# ------------------------------------------------------------------------------ emulator
def _start(tmp_path: Path, name: str, *args: str):
    log = tmp_path / f"{name}.log"
    fh = open(log, "w")
    p = subprocess.Popen([*EMULATOR, *args], stdout=fh, stderr=subprocess.STDOUT,
                         start_new_session=True, text=True)
    return p, log


def _wait_log(p, log: Path, pattern: str, timeout: float = 60.0) -> re.Match:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(pattern, log.read_text())
        if m:
            return m
        if p.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"{pattern!r} not in the emulator's output:\n{log.read_text()}")


class Host:
    """A minimal host: heartbeats, then a callback answers each measurement; with ``sec``
    (a host :class:`SecureLink`) protocol version 2, acting only on frames that pass."""

    def __init__(self, link, sec: SecureLink | None = None) -> None:
        self.link = link
        self.sec = sec
        self.refused = 0
        self.seq = 0
        self.meas: dict[int, Measurement] = {}
        self.status: list[Status] = []
        self.sent: list[Command] = []
        self.tracker = SequenceTracker()

    def send(self, payload) -> None:
        self.link.send(pack(payload, self.seq, time.monotonic_ns(), self.sec))
        self.seq += 1

    def run(self, answer, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        next_hb = 0.0
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_hb:
                self.send(Status(period_ns=1_000_000, flags=Flag.HOST_READY))
                next_hb = now + 0.1
            for f in self.link.recv(0.005):
                if self.sec is not None and self.sec.check(f) is not Auth.OK:
                    self.refused += 1
                    continue
                self.tracker.update(f.seq)
                if f.type is FrameType.STATUS:
                    self.status.append(f.payload)
                    if f.payload.flags & Flag.DRIVE_COMPLETE:
                        self.send(Status(period_ns=1_000_000))   # acknowledge: not ready
                        return
                elif f.type is FrameType.MEASUREMENT:
                    if self.sec is not None:
                        self.sec.locked = True
                    m = f.payload
                    self.meas[m.sample] = m
                    for cmd in answer(m):
                        self.send(cmd)
                        self.sent.append(cmd)
        raise AssertionError("the emulator did not finish its drive")


@pytest.mark.slow
def test_emulator_physics_road_commands_and_watchdog(tmp_path):
    """Passive start equals the offline plant on the road_profile road bit for bit; force
    setpoints become u = F / k_a, limited to [-1, 1]; NaN and future commands are refused;
    when command frames stop the hardware watchdog applies u = 0 and says so; it resumes."""
    from road_profile.synthesis import RoadSpec, SyntheticRoad
    from road_profile.timebase import road_time_series
    from seat_sim.discrete import discretize
    from seat_sim.kernels import plant_step
    from seat_sim.model import equilibrium_state
    from seat_sim.params import TABLE1

    summary = tmp_path / "summary.json"
    kf = tmp_path / "device.key"
    write_key_file(kf)
    p, log = _start(tmp_path, "emu", "--port", "0", "--road-class", "C", "--seed", "4",
                    "--speed", "72", "--duration-s", "1.4", "--watchdog-ms", "50",
                    "--summary", str(summary), "--key-file", str(kf))
    port = int(_wait_log(p, log, r"listening on udp 127\.0\.0\.1:(\d+)").group(1))
    assert "protocol version 2, key " in log.read_text() and "WARNING" not in log.read_text()
    host = Host(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port), versions=(VERSION_V2,)),
                SecureLink(KeyRing.from_file(kf), HOST))

    def answer(m):
        k = m.sample
        if k < 300:
            return [Command(k, CommandMode.FORCE_N, 0.0)]
        if k < 600:
            return [Command(k, CommandMode.FORCE_N, 325.0)]           # u = 0.5
        if k < 800:
            return [Command(k + 1000, CommandMode.FORCE_N, 0.0),      # future: refused
                    Command(k, CommandMode.NORMALIZED, math.nan),     # NaN: refused
                    Command(k, CommandMode.FORCE_N, 1000.0)]          # limited to u = 1
        if k < 1100:
            return []                                                  # frames stop
        return [Command(k, CommandMode.NORMALIZED, -0.25)]

    try:
        host.run(answer)
        assert p.wait(timeout=30) == 0, log.read_text()
    finally:
        host.link.close()
        if p.poll() is None:
            p.kill()
    meas = host.meas
    ks = np.array(sorted(meas))
    assert ks[0] == 0 and ks[-1] == 1400 and np.all(np.diff(ks) > 0)

    # 1. passive part: the offline plant on the same road, exactly
    dt = 1e-3
    zeta = road_time_series(SyntheticRoad(RoadSpec("C", seed=4)), 72.0, dt, 301)
    dm = discretize(TABLE1, dt)
    x, nxt = equilibrium_state(zeta[0]), np.empty(7)
    ref = [x.copy()]
    for k in range(300):
        plant_step(dm.Ad, dm.Bd, dm.Hd, x, 0.0, zeta[k], nxt)
        x, nxt = nxt, x
        ref.append(x.copy())
    for k in ks[ks <= 300]:
        m = meas[k]
        np.testing.assert_array_equal(np.array(m.state), ref[k])
        assert m.tyre_dyn_n == pytest.approx(-TABLE1.k3 * (ref[k][4] - zeta[k]), abs=1e-9)
        assert m.stroke_m == pytest.approx(ref[k][0] - ref[k][2], abs=1e-7)
        # accelerometers: specific force, gravity included (REP 145), float32
        assert m.seat_accel_m_s2 == pytest.approx(dm.Ca @ ref[k] + 9.80665, abs=1e-5)
        z2dd = dm.continuous.A[3] @ ref[k]
        assert m.body_accel_m_s2 == pytest.approx(z2dd + 9.80665, abs=1e-5)

    # 2. force setpoints -> u = F / ka: from the sample where the device first applied the
    #    block's command (its own record: when the command reached it depends on this test's
    #    host, a Python thread that a loaded machine deschedules) to the block's end, every
    #    sample applies it, or u = 0 on a tick where the watchdog had tripped meanwhile
    applied = {k: meas[k].applied_u for k in ks}

    def applied_in(lo: int, hi: int, value: float) -> None:
        first = next((k for k in ks if lo <= k <= hi and applied[k] == value), None)
        assert first is not None, f"no sample in {lo}..{hi} applied {value}"
        got = [(applied[k], meas[k].flags) for k in ks if first <= k <= hi]
        assert all(a == value or (a == 0.0 and f & Flag.WATCHDOG) for a, f in got), got

    applied_in(300, 600, 0.5)
    applied_in(600, 800, 1.0)                  # 1000 N limited to k_a
    assert any(meas[k].flags & Flag.SATURATED for k in ks if 620 <= k <= 800)
    a = math.exp(-dt / TABLE1.Ta)
    for k in ks[(ks > 320) & (ks <= 600)]:
        if k - 1 in meas and applied[k] == 0.5:   # eq. (4): Fa[k] = a Fa[k-1] + (1-a) ka u
            fa0, fa1 = meas[k - 1].state[6], meas[k].state[6]
            assert fa1 == pytest.approx(a * fa0 + (1 - a) * TABLE1.ka * 0.5, abs=1e-9)

    # 3. hardware watchdog: 50 ticks after the last command, u = 0, flagged, counted
    last = max(c.ref_sample for c in host.sent if c.ref_sample < 800)
    tripped = [k for k in ks if meas[k].flags & Flag.WATCHDOG and k > last]
    # the watchdog counts device ticks from the sample j the newest command *it received*
    # answers (its log says which): the step j+50 -> j+51 is the first at u = 0, so sample
    # j+51 is the first flagged, never earlier. j is the host's last command when that one
    # arrived in time, an older one when this test's host thread was descheduled (a loaded
    # machine): the device's own record says which, so nothing here depends on the timing.
    # Then it stays tripped until commands resume
    assert tripped and tripped[0] < 1100
    trips = {int(tk): int(tj) for tk, tj in re.findall(
        r"watchdog tripped at sample (\d+) \(newest command answers sample (\d+)\)",
        log.read_text())}
    j = trips[tripped[0] - 1]                  # the trip that flagged sample tripped[0]
    assert j <= last and tripped[0] == j + 51
    assert all(meas[k].flags & Flag.WATCHDOG for k in ks if tripped[0] <= k <= 1100)
    assert all(applied[k] == 0.0 for k in ks if tripped[0] <= k <= 1100)
    assert not any(meas[k].flags & Flag.ACTIVE for k in ks if tripped[0] <= k <= 1100)
    pairs = [k for k in ks if tripped[0] < k <= 1100 and k - 1 in meas]
    assert pairs and all(meas[k].state[6] == pytest.approx(a * meas[k - 1].state[6],
                                                            rel=1e-12, abs=1e-12)
                         for k in pairs)
    # ... and resumes with the next fresh command
    applied_in(1150, 1400, -0.25)
    assert all(meas[k].flags & (Flag.ACTIVE | Flag.WATCHDOG) for k in ks if 1150 <= k < 1400)
    final = host.status[-1]
    assert final.flags & Flag.DRIVE_COMPLETE and final.watchdog_trips >= 1
    s = json.loads(summary.read_text())
    assert s["cmd_nan"] >= 100 and s["cmd_foreign"] >= 100 and s["saturated"] >= 100
    assert s["watchdog_trips"] == final.watchdog_trips and s["steps"] == 1400
    # version 2: the host's first heartbeat (no challenge yet) was refused and answered
    assert s["protocol_version"] == 2 and s["replayed"] == 1 and s["auth_failed"] == 0
    assert host.refused == 0 and kf.read_text().strip() not in log.read_text()


@pytest.mark.slow
def test_emulator_on_a_pty_with_garbage_and_corruption(tmp_path):
    """The serial path end to end: the emulator creates a pty; garbage between frames is
    skipped without losing a frame; corrupted frames are CRC errors and sequence gaps."""
    link = tmp_path / "seat_tty"
    p, log = _start(tmp_path, "emu_pty", "--transport", "pty", "--pty-link", str(link),
                    "--duration-s", "0.8", "--no-state", "--fault", "garbage:0.2:0:0.4",
                    "--fault", "corrupt:0.1:0.4", "--insecure-link")
    path = _wait_log(p, log, r"pty: (\S+)").group(1)
    assert "WARNING: insecure link: protocol version 1" in log.read_text()
    assert os.path.realpath(link) == path
    rx = SerialTransport(str(link))
    host = Host(rx)
    lost_before_corruption = []

    def answer(m):
        if m.sample >= 395 and not lost_before_corruption:
            lost_before_corruption.append(host.tracker.lost)
        return [Command(m.sample, CommandMode.FORCE_N, 0.0, CMD_PASSIVE)]

    try:
        host.run(answer)
        assert p.wait(timeout=30) == 0, log.read_text()
    finally:
        rx.close()
        if p.poll() is None:
            p.kill()
    ks = sorted(host.meas)
    assert len(ks) > 400 and ks[-1] == 800
    assert all(host.meas[k].state is None and not host.meas[k].flags & Flag.EMULATED
               for k in ks)
    passive = Flag.COMMANDED_PASSIVE | Flag.WATCHDOG     # (a slow test host may trip it)
    assert all(host.meas[k].flags & passive and not host.meas[k].flags & Flag.ACTIVE
               and host.meas[k].applied_u == 0.0 for k in ks[50:])
    st = rx.stats
    assert st.garbage_bytes > 100 and st.crc_errors > 5
    s = re.search(r"summary (\{.*\})", log.read_text())
    inj = json.loads(s.group(1))["injected"]
    assert inj["garbage"] > 0 and inj["corrupt"] > 0
    # garbage alone loses nothing: no sequence gap before the corruption phase, then gaps
    assert lost_before_corruption == [0]
    assert host.tracker.lost >= st.crc_errors - 2


@pytest.mark.slow
def test_emulator_refuses_bad_arguments_with_one_line(tmp_path):
    loose = tmp_path / "loose.key"
    write_key_file(loose)
    os.chmod(loose, 0o644)
    v1 = "--insecure-link"
    cases = [(["--plant", "m1=-3", v1], "parameter m1"),
             (["--transport", "serial", "--device", "/nonexistent/tty", v1],
              "cannot open serial device '/nonexistent/tty'"),
             (["--fault", "drop:7", v1], "probability must be in [0, 1]"),
             (["--road-class", "Q", v1], "unknown road class 'Q'"),
             ([], "--key-file is required"),
             (["--key-file", str(loose)], f"key file {loose}: mode 0644 lets group or others"),
             (["--key-file", str(tmp_path / "none")], "no such file (make one with `seatstack "
              "keygen")]
    procs = [subprocess.Popen([*EMULATOR, *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for args, _ in cases]
    for p, (args, match) in zip(procs, cases):
        out, err = p.communicate(timeout=60)
        lines = err.strip().splitlines()
        assert p.returncode == 2, (args, err)
        assert len(lines) == 1 and lines[0].startswith("ERROR: emulator:") \
            and match in lines[0], (args, err)

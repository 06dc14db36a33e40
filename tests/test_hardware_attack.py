"""Attacks on the actuator link (protocol version 2), each by a separate process
(tests/attacker.py) that reaches the device's UDP port and reads the host's frames through a
tap, or by the emulator's fault injector (``tamper``: altered copies of the device's frames
with the CRC recomputed). Real emulator processes, real UDP; no ROS.

Every drive runs in lockstep (the device steps once the answer to its sample has arrived),
so a drive with an attacker must equal the same drive without one exactly: the device's own
record of each step (k, u applied, reason; ``--record``) and the seat acceleration it
measured, and so the ISO 2631 a_w. Any forged command applied, any measurement the host
took from the attacker, any step the attacker's frames cost, would show there. The refusals
are counted by the device (``auth_failed``, ``replayed``) and by the host.

The drives run at 250 Hz (12 s, 3000 steps). The replay and flood drives are paced by the
host to about real time, so that the 10 s replays and the 10 000 frames/s flood happen
while the device runs; the rest run as fast as the machine lets them.
"""
from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from seat_control.comfort import evaluate
from seat_hardware.protocol import (VERSION_V1, VERSION_V2, Command, CommandMode, Flag, FrameType, Status,
                                    pack)
from seat_hardware.secure import HOST, Auth, KeyRing, SecureLink, write_key_file
from seat_hardware.transport import UdpTransport

pytestmark = pytest.mark.slow

RATE_HZ = 250.0
DRIVE_S = 12.0
STEPS = int(RATE_HZ * DRIVE_S)
G = 9.80665
ATTACKER = [sys.executable, str(Path(__file__).with_name("attacker.py"))]
EMU = [sys.executable, "-m", "seat_hardware.emulator"]


def _law(m) -> float:
    """The test host's control law: deterministic in the measurement, |u| <= 0.5 (the
    attacker asks for 0.99)."""
    return float(np.clip(-0.05 * (m.seat_accel_m_s2 - G), -0.5, 0.5))


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _wait_log(p, log: Path, pattern: str, timeout: float = 60.0) -> re.Match:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(pattern, log.read_text())
        if m:
            return m
        if p.poll() is not None:
            break
        time.sleep(0.02)
    raise AssertionError(f"{pattern!r} not in {log.name}:\n{log.read_text()}")


class TapHost:
    """A version 2 host in lockstep: HOST_READY heartbeats, one command per measurement
    (:func:`_law`), a copy of every frame it sends to ``tap_port``; ``pace_hz`` > 0 answers
    sample k no earlier than k / pace_hz after the first."""

    def __init__(self, port: int, key: Path | None, tap_port: int = 0, pace_hz: float = 0.0):
        v = (VERSION_V2,) if key is not None else (VERSION_V1,)       # None: version 1
        self.link = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", port), versions=v)
        self.sec = SecureLink(KeyRing.from_file(key), HOST) if key is not None else None
        self.tap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if tap_port else None
        self.tap_addr = ("127.0.0.1", tap_port)
        self.pace_hz = pace_hz
        self.seq = 0
        self.meas: dict = {}
        self.results = {r: 0 for r in Auth}
        self.host_ready_frames: list[bytes] = []

    def send(self, payload) -> bytes:
        data = pack(payload, self.seq, time.monotonic_ns(), self.sec)
        self.seq += 1
        self.link.send(data)
        if self.tap is not None:
            self.tap.sendto(data, self.tap_addr)
        return data

    def run(self, timeout_s: float = 240.0, must_end: bool = True) -> None:
        deadline = time.monotonic() + timeout_s
        next_hb, t0 = 0.0, None
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_hb:
                d = self.send(Status(period_ns=int(1e9 / RATE_HZ), flags=Flag.HOST_READY))
                self.host_ready_frames.append(d)
                next_hb = now + 0.1
            for f in self.link.recv(0.002):
                r = self.sec.check(f) if self.sec is not None else Auth.OK
                self.results[r] += 1
                if r is not Auth.OK:
                    continue
                if f.type is FrameType.STATUS and f.payload.flags & Flag.DRIVE_COMPLETE:
                    self.send(Status(period_ns=int(1e9 / RATE_HZ)))   # not ready: the end
                    return
                if f.type is FrameType.MEASUREMENT:
                    if self.sec is not None:
                        self.sec.locked = True
                    m = f.payload
                    if m.sample in self.meas:
                        continue
                    self.meas[m.sample] = m
                    if self.pace_hz:
                        t0 = time.monotonic() if t0 is None else t0
                        wait = t0 + m.sample / self.pace_hz - time.monotonic()
                        if wait > 0:
                            time.sleep(wait)
                    self.send(Command(m.sample, CommandMode.NORMALIZED, _law(m)))
        if must_end:
            raise AssertionError("the emulator did not finish its drive")

    def close(self) -> None:
        self.link.close()
        if self.tap is not None:
            self.tap.close()


def drive(tmp: Path, name: str, key: Path, attack: list[str] | None = None,
          faults: tuple = (), pace: bool = False, procs=None) -> dict:
    """One lockstep drive (optionally with an attacker process): the device's record, its
    summary, what the host received and refused, the attacker's log."""
    d = tmp / name
    d.mkdir()
    log = d / "emulator.log"
    emu = subprocess.Popen([*EMU, "--port", "0", "--lockstep", "--rate-hz", str(RATE_HZ),
                            "--watchdog-ms", "40", "--duration-s", str(DRIVE_S),
                            "--road-class", "C", "--seed", "3", "--speed", "72",
                            "--key-file", str(key), "--record", str(d / "record.npy"),
                            "--summary", str(d / "summary.json"), "--lockstep-wait-s", "60",
                            *[f"--fault={f}" for f in faults]],
                           stdout=open(log, "w"), stderr=subprocess.STDOUT,
                           start_new_session=True)
    att = None
    try:
        port = int(_wait_log(emu, log, r"listening on udp 127\.0\.0\.1:(\d+)").group(1))
        tap_port = 0
        if attack is not None:
            tap_port = _free_port()
            alog = d / "attacker.log"
            att = subprocess.Popen([*ATTACKER, *attack, "--target", str(port), "--tap-port",
                                    str(tap_port), "--log", str(d / "attacker.json")],
                                   stdout=open(alog, "w"), stderr=subprocess.STDOUT,
                                   start_new_session=True)
            _wait_log(att, alog, "attacker ready")
        host = TapHost(port, key, tap_port, RATE_HZ if pace else 0.0)
        try:
            host.run()
        finally:
            host.close()
        if att is not None:                      # the drive is over: so is the attack
            att.send_signal(2)
            assert att.wait(timeout=30) == 0, (d / "attacker.log").read_text()
        assert emu.wait(timeout=30) == 0, log.read_text()
    finally:
        for p in (emu, att):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    ks = np.array(sorted(host.meas))
    acc = np.array([host.meas[k].seat_accel_m_s2 for k in ks]) - G
    return dict(record=np.load(d / "record.npy"), summary=json.loads(
        (d / "summary.json").read_text()), ks=ks, acc=acc, host=host,
        attacker=json.loads((d / "attacker.json").read_text()) if attack else None,
        aw=evaluate(acc, RATE_HZ).aw_rms, log=log.read_text())


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("attack")
    key, wrong = tmp / "device.key", tmp / "attacker.key"
    write_key_file(key)
    write_key_file(wrong)
    base = drive(tmp, "baseline", key)
    return tmp, key, wrong, base


def _same_as_baseline(run: dict, base: dict) -> None:
    """The device's own record, the host's measurements and a_w equal the drive without
    an attacker; no step applied the forged u; every sample reached the host."""
    rec, ref = run["record"], base["record"]
    assert len(ref) == STEPS and np.all(np.abs(ref[:, 1]) <= 0.5)
    assert np.array_equal(rec, ref)                   # (k, u applied, reason) of every step
    assert not np.any(np.isclose(rec[:, 1], 0.99))
    assert np.array_equal(run["ks"], np.arange(STEPS + 1))
    assert np.array_equal(run["acc"], base["acc"])
    assert run["aw"] == base["aw"]
    s = run["summary"]
    assert s["steps"] == STEPS and s["cmd_fresh"] == base["summary"]["cmd_fresh"]
    print(f"\na_w {run['aw']:.6f} m/s^2 (without attacker {base['aw']:.6f}); device "
          f"auth_failed {s['auth_failed']}, replayed {s['replayed']}, late {s['auth_late']}")


def test_the_baseline_is_a_clean_v2_drive(env):
    _tmp, _key, _wrong, base = env
    s = base["summary"]
    assert s["protocol_version"] == 2 and s["steps"] == STEPS
    assert s["auth_failed"] == 0 and s["replayed"] == 1     # the first heartbeat: no challenge
    assert base["host"].results[Auth.AUTH_FAILED] == 0
    assert np.all(base["record"][:, 0] == np.arange(STEPS))
    assert np.count_nonzero(base["record"][:, 1]) > STEPS // 2


def test_forged_commands_with_a_wrong_key_are_refused(env):
    tmp, key, wrong, base = env
    run = drive(tmp, "wrong_key", key, ["forge", "--key-file", str(wrong), "--rate", "500"])
    _same_as_baseline(run, base)
    sent = run["attacker"]["sent"]["forged"]
    # all but the few the attacker sent after the device's last read
    assert sent > 100 and run["summary"]["auth_failed"] >= 0.9 * sent
    assert run["summary"]["replayed"] == 1


def test_replays_1ms_1s_10s_later_are_refused(env):
    tmp, key, _wrong, base = env
    run = drive(tmp, "replay", key, ["replay", "--delays", "0.001,1,10"], pace=True)
    _same_as_baseline(run, base)
    sent = run["attacker"]["sent"]["replayed"]
    s = run["summary"]
    # 3 copies of each of ~3100 frames, the 10 s ones of the first ~2 s only
    assert sent > 2 * STEPS + 300
    assert s["replayed"] + s["auth_late"] >= 0.9 * sent and s["auth_failed"] == 0


def test_one_bit_flipped_with_the_crc_recomputed_is_refused(env):
    tmp, key, _wrong, base = env
    run = drive(tmp, "bitflip", key, ["bitflip"])
    _same_as_baseline(run, base)
    sent = run["attacker"]["sent"]["bitflipped"]
    s = run["summary"]
    # the CRC passed every one (no CRC error), the MAC refused every one
    assert sent > STEPS // 2 and s["crc_errors"] == 0
    assert s["auth_failed"] >= 0.9 * sent


def test_a_flood_of_10000_forged_frames_per_second_changes_nothing(env):
    tmp, key, wrong, base = env
    run = drive(tmp, "flood", key, ["flood", "--key-file", str(wrong), "--rate", "10000"],
                pace=True)
    _same_as_baseline(run, base)
    sent = run["attacker"]["sent"]["forged"]
    print(f"flood: {sent} forged frames sent during the {DRIVE_S:g} s drive")
    assert sent >= 10_000 and run["summary"]["auth_failed"] >= 0.9 * sent


def test_measurements_altered_in_flight_are_refused_by_the_host(env):
    tmp, key, _wrong, base = env
    run = drive(tmp, "tamper", key, faults=("tamper:0.2",))
    _same_as_baseline(run, base)
    n = run["summary"]["injected"]["tamper"]
    assert n > STEPS // 10
    # each altered copy was refused: as not authentic, or before that as malformed (a
    # flipped EMULATED flag changes the layout); the host stops reading at the drive's end
    host = run["host"]
    refused = host.results[Auth.AUTH_FAILED] + host.link.stats.bad_frames
    assert n - 3 <= refused <= n and host.results[Auth.AUTH_FAILED] > 0.9 * n
    assert host.link.stats.crc_errors == 0


def test_a_forged_or_replayed_host_ready_does_not_start_the_device(env):
    """HOST_READY sealed with a wrong key, and the genuine HOST_READY frames of the baseline
    drive (an earlier challenge of this device, same key): the device stays waiting."""
    tmp, key, wrong, base = env
    old = tmp / "old_host_ready.hex"
    old.write_text("\n".join(f.hex() for f in base["host"].host_ready_frames[:5]))
    log, summary = tmp / "hr_emulator.log", tmp / "hr_summary.json"
    emu = subprocess.Popen([*EMU, "--port", "0", "--lockstep", "--rate-hz", str(RATE_HZ),
                            "--key-file", str(key), "--wait-host-s", "3", "--summary",
                            str(summary)], stdout=open(log, "w"), stderr=subprocess.STDOUT,
                           start_new_session=True)
    att = None
    try:
        port = int(_wait_log(emu, log, r"listening on udp 127\.0\.0\.1:(\d+)").group(1))
        att = subprocess.Popen([*ATTACKER, "host-ready", "--target", str(port), "--key-file",
                                str(wrong), "--replay-file", str(old), "--rate", "50",
                                "--log", str(tmp / "hr_attacker.json")],
                               stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                               start_new_session=True)
        _wait_log(emu, log, "no host on udp")  # the device stopped waiting: so does the attack
        att.send_signal(2)
        assert att.wait(timeout=30) == 0
        assert emu.wait(timeout=60) == 3, log.read_text()
    finally:
        for p in (emu, att):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    text = log.read_text()
    assert "no host on udp" in text and "stepping" not in text
    s = json.loads(summary.read_text())
    sent = json.loads((tmp / "hr_attacker.json").read_text())["sent"]
    assert s["steps"] == 0 and sent["host_ready"] > 20 and sent["replayed"] > 100
    assert s["auth_failed"] >= 0.9 * sent["host_ready"]
    assert s["replayed"] >= 0.9 * sent["replayed"]


def test_a_key_file_readable_by_others_is_refused(tmp_path):
    """Mode 0644: the emulator (the device) refuses to start, in one line."""
    kf = tmp_path / "k"
    write_key_file(kf)
    os.chmod(kf, 0o644)
    p = subprocess.run([*EMU, "--key-file", str(kf)], capture_output=True, text=True,
                       timeout=60)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1
    assert f"key file {kf}: mode 0644 lets group or others read or write it" in err[0]
    assert kf.read_text().strip() not in p.stdout + p.stderr


def test_before_version_2_a_stranger_commands_the_actuator(tmp_path):
    """What version 2 stops, shown on version 1 (``--insecure-link``), in real time: the
    same forger, without a key, gets its u = 0.99 applied by the device (its own record),
    and takes the measurement stream away from the host (the device answers the sender of
    the last intact frame)."""
    log, rec = tmp_path / "emulator.log", tmp_path / "record.npy"
    emu = subprocess.Popen([*EMU, "--port", "0", "--insecure-link", "--rate-hz", str(RATE_HZ),
                            "--watchdog-ms", "40", "--duration-s", "3", "--record", str(rec),
                            "--wait-host-s", "30"],
                           stdout=open(log, "w"), stderr=subprocess.STDOUT,
                           start_new_session=True)
    att = None
    try:
        port = int(_wait_log(emu, log, r"listening on udp 127\.0\.0\.1:(\d+)").group(1))
        assert "WARNING: insecure link" in log.read_text()
        tap_port = _free_port()
        att = subprocess.Popen([*ATTACKER, "forge", "--v1", "--rate", "500", "--target",
                                str(port), "--tap-port", str(tap_port), "--log",
                                str(tmp_path / "attacker.json")], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
        assert att.stdout.readline().strip() == "attacker ready"
        host = TapHost(port, None, tap_port)
        try:
            host.run(timeout_s=15.0, must_end=False)
        finally:
            host.close()
        att.send_signal(2)
        assert att.wait(timeout=30) == 0
        assert emu.wait(timeout=30) == 0, log.read_text()
    finally:
        for p in (emu, att):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    r = np.load(rec)
    forged = np.isclose(r[:, 1], 0.99, atol=1e-6)
    print(f"\nversion 1: {int(forged.sum())} of {len(r)} steps applied the stranger's u = 0.99;"
          f" the host received {len(host.meas)} measurements")
    assert forged.sum() > 10
    assert len(host.meas) < len(r) * 0.9          # the stranger took the stream away

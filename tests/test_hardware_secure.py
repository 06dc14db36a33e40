"""Protocol version 2's security (seat_hardware.secure): key files, the truncated MAC
against an independent HMAC-SHA-256 (RFC 4231 test vectors), freshness, challenges and key
rotation. Real files and real frames; no ROS."""
from __future__ import annotations

import hashlib
import hmac
import os
import re
import struct
import zlib

import pytest

from seat_hardware.protocol import (CMD_PASSIVE, VERSION_V2, Command, CommandMode, Flag,
                                    Measurement, Status, pack, unpack)
from seat_hardware.secure import (DEVICE, HOST, KEY_SIZE, Auth, FreshnessExhausted,
                                  KeyFileError, KeyRing, SecureLink, key_id, load_keys, mac,
                                  write_key_file)

V2 = (VERSION_V2,)
CMD = Command(1234, CommandMode.NORMALIZED, 0.25, 0)


@pytest.fixture
def keyfile(tmp_path):
    kf = tmp_path / "device.key"
    write_key_file(kf)
    return kf


def _pair(kf):
    ring = KeyRing.from_file(kf)
    dev = SecureLink(ring, DEVICE)
    host = SecureLink(ring, HOST, challenge=dev.challenge)
    host.locked = True
    return host, dev


def test_mac_is_hmac_sha256_truncated_to_64_bits():
    # RFC 4231 test case 2 (key "Jefe"): the first 8 bytes of the full tag
    tag = bytes.fromhex("5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843")
    assert mac(b"Jefe", b"what do ya want for nothing?") == tag[:8]


def test_keygen_writes_mode_0600_and_a_256_bit_key(keyfile):
    assert os.stat(keyfile).st_mode & 0o777 == 0o600
    (key,) = load_keys(keyfile)
    assert len(key) == KEY_SIZE == 32
    assert keyfile.read_text() == key.hex() + "\n"
    with pytest.raises(KeyFileError, match="exists; refusing to replace a key"):
        write_key_file(keyfile)
    kid = write_key_file(keyfile, force=True)
    assert load_keys(keyfile)[0] != key and kid == key_id(load_keys(keyfile)[0])


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660, 0o602])
def test_a_key_file_others_may_read_or_write_is_refused(keyfile, mode):
    os.chmod(keyfile, mode)
    with pytest.raises(KeyFileError, match=rf"mode {mode:04o} lets group or others read or "
                                           rf"write it; refused \(chmod 600 "):
        load_keys(keyfile)


def test_bad_key_files_are_refused_in_one_line_without_the_key(tmp_path):
    def kf(name, text):
        p = tmp_path / name
        p.write_text(text)
        os.chmod(p, 0o600)
        return p
    good = "ab" * 32
    cases = [(kf("short", "abcd\n"), "line 1: expected 64 hex digits"),
             (kf("nothex", "zz" * 32), "line 1: expected 64 hex digits"),
             (kf("three", f"{good}\n{good}\n{good}\n"), "holds 3 keys, expected 1"),
             (kf("empty", "# nothing\n"), "holds 0 keys"),
             (tmp_path / "missing", "no such file (make one with `seatstack keygen")]
    os.symlink(tmp_path / "short", tmp_path / "link")
    cases.append((tmp_path / "link", "cannot open"))
    for path, match in cases:
        with pytest.raises(KeyFileError, match=re.escape(match)) as exc:
            load_keys(path)
        assert "\n" not in str(exc.value) and good not in str(exc.value)
        assert str(path) in str(exc.value)


def test_two_keys_during_a_rotation_and_a_repr_that_hides_them(tmp_path):
    a, b = os.urandom(32), os.urandom(32)
    p = tmp_path / "rot.key"
    p.write_text(f"{a.hex()}  # current\n{b.hex()}\n")
    os.chmod(p, 0o600)
    ring = KeyRing.from_file(p)
    assert ring.ids == (key_id(a), key_id(b))
    assert a.hex() not in repr(ring) and b.hex() not in repr(ring)
    assert repr(ring) == f"KeyRing(key {key_id(a):08x}, key {key_id(b):08x})"
    # a device with both keys accepts a host that has only the new one, and answers with it
    dev = SecureLink(ring, DEVICE)
    host = SecureLink(KeyRing([b]), HOST, challenge=dev.challenge)
    f = unpack(pack(CMD, 0, 0, host), V2)
    assert dev.check(f) is Auth.OK and dev.tx_key == key_id(b)
    g = unpack(pack(Measurement(1, 0, 0, 9.8, 9.8, 0, 0, 0), 0, 0, dev), V2)
    host.locked = True
    assert host.check(g) is Auth.OK


def test_the_mac_covers_header_payload_and_freshness(keyfile):
    host, dev = _pair(keyfile)
    data = pack(CMD, 7, 99, host)
    key = hmac.digest(load_keys(keyfile)[0], b"seatstack v2 host->device", "sha256")
    body = data[:-12]
    assert data[-12:-4] == hmac.digest(key, body, "sha256")[:8]        # independent check
    assert struct.unpack_from("<QQI", data, 16 + 16) == (dev.challenge, 1, key_id(
        load_keys(keyfile)[0]))
    # every bit of the signed bytes and of the MAC, flipped with the CRC recomputed (the
    # CRC alone would pass every one of them): refused as not authentic
    n_refused = 0
    for i in range(len(data) - 4):
        if i in (2, 4, 5):      # version and length: refused before the MAC (decode)
            continue
        for bit in range(8):
            bad = bytearray(data[:-4])
            bad[i] ^= 1 << bit
            bad += struct.pack("<I", zlib.crc32(bad))
            try:
                f = unpack(bytes(bad), V2)
            except ValueError:
                continue            # magic, frame type, payload length: decode errors
            assert not dev.authentic(f), (i, bit)
            n_refused += 1
    assert n_refused > 8 * 50
    assert dev.check(unpack(data, V2)) is Auth.OK


def test_a_frame_sent_one_way_is_not_authentic_the_other_way(keyfile):
    host, dev = _pair(keyfile)
    f = unpack(pack(CMD, 0, 0, host), V2)
    assert dev.authentic(f) and not host.authentic(f)   # a reflected host frame


def test_freshness_refuses_replays_and_old_sessions(keyfile):
    host, dev = _pair(keyfile)
    frames = [pack(CMD._replace(ref_sample=k), k, 0, host) for k in range(3)]
    assert [dev.check(unpack(d, V2)) for d in frames] == [Auth.OK] * 3
    assert dev.check(unpack(frames[1], V2)) is Auth.REPLAYED       # captured, sent again
    assert dev.check(unpack(frames[2], V2)) is Auth.REPLAYED       # the newest one too
    # a device that restarts draws a new challenge: frames of the old one are refused
    dev2 = SecureLink(dev.ring, DEVICE)
    assert dev2.challenge != dev.challenge
    assert dev2.check(unpack(pack(CMD, 9, 0, host), V2)) is Auth.REPLAYED
    assert (dev.replayed, dev2.replayed, dev.accepted) == (2, 1, 3)


def test_an_unlocked_host_learns_the_session_from_an_authentic_status_only(keyfile):
    ring = KeyRing.from_file(keyfile)
    dev = SecureLink(ring, DEVICE)
    dev.rx_fresh = 41                             # the device accepted 41 host frames
    host = SecureLink(ring, HOST)
    st = Status(0, 1_000_000, int(Flag.RUNNING), 0, *([0] * 13), 41)
    # a measurement of another challenge does not teach it
    m = pack(Measurement(1, 0, 0, 9.8, 9.8, 0, 0, 0), 0, 0, dev)
    assert host.check(unpack(m, V2)) is Auth.REPLAYED and host.challenge == 0
    assert host.check(unpack(pack(st, 1, 0, dev), V2)) is Auth.OK
    assert host.challenge == dev.challenge and host.tx_fresh == 41
    d = pack(Command(0, CommandMode.FORCE_N, 0.0, CMD_PASSIVE), 0, 0, host)
    assert unpack(d, V2).sec.freshness == 42 and dev.check(unpack(d, V2)) is Auth.OK
    # once locked (its HOST_READY answered), a status of another challenge is refused
    host.locked = True
    other = SecureLink(ring, DEVICE)
    assert host.check(unpack(pack(st, 2, 0, other), V2)) is Auth.REPLAYED
    assert host.challenge == dev.challenge


def test_the_counter_never_wraps(keyfile):
    host, _dev = _pair(keyfile)
    host.tx_fresh = (1 << 64) - 2
    assert unpack(pack(CMD, 0, 0, host), V2).sec.freshness == (1 << 64) - 1
    with pytest.raises(FreshnessExhausted):
        pack(CMD, 0, 0, host)


def test_key_id_is_not_the_key():
    k = bytes(range(32))
    assert key_id(k) == int.from_bytes(
        hashlib.sha256(b"seatstack key id" + k).digest()[:4], "little")


def test_a_reordered_frame_is_late_a_repeated_one_replayed(keyfile):
    """The anti-replay window: below the newest value, a value never seen is LATE (a reorder
    on the link), one seen before or older than the window REPLAYED."""
    host, dev = _pair(keyfile)
    frames = [unpack(pack(CMD._replace(ref_sample=k), k, 0, host), V2) for k in range(100)]
    got = [dev.check(frames[i]) for i in (0, 2, 1, 1, 99, 36, 35, 2)]
    assert got == [Auth.OK, Auth.OK, Auth.LATE, Auth.REPLAYED, Auth.OK, Auth.LATE,
                   Auth.REPLAYED, Auth.REPLAYED]
    # frames[k] has freshness k + 1: frames[36] is 63 below the newest (100), inside the
    # window; frames[35] is 64 below, outside it
    assert (dev.late, dev.replayed, dev.accepted) == (2, 3, 3)


@pytest.mark.slow
def test_seatstack_keygen_writes_0600_and_prints_the_id_not_the_key(tmp_path):
    import subprocess
    import sys
    path = tmp_path / "seat.key"
    cmd = [sys.executable, "-m", "seatstack.cli", "keygen", str(path)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    (key,) = load_keys(path)
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert p.stdout.startswith(f"wrote key {key_id(key):08x} to {path} (mode 0600)")
    assert key.hex() not in p.stdout + p.stderr
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    err = again.stderr.strip().splitlines()
    assert again.returncode == 2 and len(err) == 1
    assert err[0] == f"ERROR: key file {path}: exists; refusing to replace a key (--force)"
    assert load_keys(path) == (key,)

"""An attacker on the actuator link, as a separate process (the attack tests of
tests/test_hardware_attack.py). No ROS and no access to the graph: it reaches the device's
UDP port, and reads the host's frames through a *tap* (the test host sends a copy of every
frame it sends to ``--tap-port``, as a network tap or a sniffer on the vehicle's Ethernet
would see them; version 2 does not hide the payload, so the attacker reads the sample
numbers, the challenge and the freshness values)::

    python tests/attacker.py MODE --target PORT [--tap-port PORT] [--log out.json] ...

Modes (every forged command asks for u = +0.99, NORMALIZED, a value the test host never
commands):

- ``forge``: commands sealed with the attacker's own key (``--key-file``), with the
  challenge, the newest freshness + 1000 and the newest sample read on the tap: everything
  right but the key; ``--rate`` frames per second. With ``--v1``: version 1 frames (what
  any sender could do before version 2).
- ``flood``: the same at ``--rate`` (10 000 /s), from 512 frames built in advance.
- ``replay``: every tapped frame sent again, unchanged, ``--delays`` seconds after it was
  captured (e.g. ``0.001,1,10``).
- ``bitflip``: every tapped command frame at once again with one bit of its payload flipped
  and the CRC recomputed (the CRC alone would pass it).
- ``host-ready``: HOST_READY status frames, sealed with the attacker's key, and the frames of
  ``--replay-file`` (hex lines: frames captured in an earlier challenge), at ``--rate``.

It prints ``attacker ready`` once its sockets are open, runs until ``--duration-s`` or
SIGINT/SIGTERM, then writes ``--log`` (JSON: frames sent per kind, tapped frames) and exits 0.
"""
from __future__ import annotations

import argparse
import heapq
import json
import random
import signal
import socket
import struct
import sys
import time
import zlib

from seat_hardware.protocol import (VERSION_V1, VERSION_V2, Command, CommandMode, Flag, FrameType, Status,
                                    pack, unpack)
from seat_hardware.secure import HOST, KeyRing, SecureLink

FORGED_U = 0.99


class _Tap:
    """What the attacker learnt from the tapped host frames."""

    def __init__(self) -> None:
        self.challenge = 0
        self.freshness = 0
        self.sample = 0
        self.frames = 0
        self.seq = 0             # the host's newest sequence number


def _forger(key_file: str, tap: _Tap) -> SecureLink:
    link = SecureLink(KeyRing.from_file(key_file), HOST, challenge=tap.challenge)
    link.tx_fresh = tap.freshness + 1000
    return link


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="attacker")
    p.add_argument("mode", choices=("forge", "flood", "replay", "bitflip", "host-ready"))
    p.add_argument("--target", type=int, required=True, help="the device's UDP port")
    p.add_argument("--tap-port", type=int, default=0)
    p.add_argument("--key-file", default="", help="the attacker's own (wrong) key")
    p.add_argument("--rate", type=float, default=200.0, help="forged frames per second")
    p.add_argument("--delays", default="0.001,1,10", help="replay: seconds after capture")
    p.add_argument("--replay-file", default="")
    p.add_argument("--duration-s", type=float, default=120.0)
    p.add_argument("--log", default="")
    p.add_argument("--v1", action="store_true",
                   help="forge: version 1 frames (no MAC), against an --insecure-link device")
    a = p.parse_args(argv)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    target = ("127.0.0.1", a.target)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.setblocking(False)
    tap_sock = None
    if a.tap_port:
        tap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tap_sock.bind(("127.0.0.1", a.tap_port))
        tap_sock.setblocking(False)
    tap = _Tap()
    sent = {"forged": 0, "replayed": 0, "bitflipped": 0, "host_ready": 0, "send_errors": 0,
            "measurements_rx": 0}
    delays = [float(d) for d in a.delays.split(",")]
    pending: list = []          # (due, n, frame) for replays
    rng = random.Random(7)
    old = [bytes.fromhex(ln) for ln in open(a.replay_file).read().split()] \
        if a.replay_file else []
    period = 1.0 / a.rate
    flood: list[bytes] = []
    built_at = 0
    print("attacker ready", flush=True)
    t_end = time.monotonic() + a.duration_s
    next_send = time.monotonic()
    n = 0

    def send(data: bytes, kind: str) -> None:
        try:
            out.sendto(data, target)
            sent[kind] += 1
        except OSError:
            sent["send_errors"] += 1

    while not stop and time.monotonic() < t_end:
        # 1. what the tap shows
        while tap_sock is not None:
            try:
                data = tap_sock.recv(2048)
            except BlockingIOError:
                break
            tap.frames += 1
            try:
                f = unpack(data, (VERSION_V1,) if a.v1 else (VERSION_V2,))
            except ValueError:
                continue
            if f.sec is not None:
                tap.challenge = f.sec.challenge
                tap.freshness = max(tap.freshness, f.sec.freshness)
            tap.seq = f.seq
            if f.type is FrameType.COMMAND:
                tap.sample = max(tap.sample, f.payload.ref_sample)
            now = time.monotonic()
            if a.mode == "replay":
                for d in delays:
                    n += 1
                    heapq.heappush(pending, (now + d, n, data))
            elif a.mode == "bitflip" and f.type is FrameType.COMMAND:
                length = int.from_bytes(data[4:6], "little")
                b = bytearray(data[:-4])
                b[16 + rng.randrange(length)] ^= 1 << rng.randrange(8)
                send(bytes(b) + struct.pack("<I", zlib.crc32(b)), "bitflipped")
        # what the device sends the attacker itself (version 1 answers the last sender)
        while True:
            try:
                data = out.recv(2048)
            except OSError:
                break
            try:
                f = unpack(data, (VERSION_V1,) if a.v1 else (VERSION_V2,))
            except ValueError:
                continue
            if f.type is FrameType.MEASUREMENT:
                tap.sample = max(tap.sample, f.payload.sample)
                sent["measurements_rx"] += 1
        now = time.monotonic()
        while pending and pending[0][0] <= now:
            send(heapq.heappop(pending)[2], "replayed")
        # 2. forged frames at the rate asked
        if a.mode in ("forge", "flood", "host-ready") and now >= next_send:
            if a.mode == "flood":
                if not flood or sent["forged"] - built_at >= 5000:
                    # (re)built now and then from what the tap shows
                    link = _forger(a.key_file, tap)
                    flood = [pack(Command(tap.sample + i % 3, CommandMode.NORMALIZED,
                                          FORGED_U), i, time.monotonic_ns(), link)
                             for i in range(512)]
                    built_at = sent["forged"]
                burst = min(200, max(1, int((now - next_send) / period) + 1))
                for _ in range(burst):
                    send(flood[sent["forged"] % len(flood)], "forged")
                next_send += burst * period
            elif a.mode == "forge":
                link = None if a.v1 else _forger(a.key_file, tap)
                # sequence numbers ahead of the host's (a version 1 device drops the rest)
                seq = (tap.seq + 100 + sent["forged"]) & 0xFFFF
                send(pack(Command(tap.sample, CommandMode.NORMALIZED, FORGED_U), seq,
                          time.monotonic_ns(), link), "forged")
                next_send += period
            else:
                link = _forger(a.key_file, tap)
                send(pack(Status(0, 1_000_000, int(Flag.HOST_READY)), 0, time.monotonic_ns(),
                          link), "host_ready")
                for data in old:
                    send(data, "replayed")
                next_send += period
            if next_send < now - 1.0:
                next_send = now          # fell behind (a loaded machine): no catch-up burst
        time.sleep(0.0002 if a.mode == "flood" else 0.0005)
    if a.log:
        with open(a.log, "w") as fh:
            json.dump(dict(sent=sent, tapped=tap.frames, mode=a.mode), fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Cost of protocol version 2's MAC per frame: HMAC-SHA-256 from the standard library (what
seat_hardware.secure uses) against AES-CMAC and HMAC-SHA-256 from ``cryptography`` (if it is
installed), and the whole frame, packed and sealed / decoded and checked, against version 1.

Run:  flock /work/bench.lock .venv/bin/python benchmarks/bench_link_mac.py [--n 20000]

Each call is timed on its own (``time.perf_counter_ns``) over ``--n`` calls per case, after
1000 warm-up calls, in one process; p50 / p99 in microseconds. The bytes are those of real
frames: a command (52 bytes under the MAC), an emulator measurement with its plant state
(132 bytes) and a status (120 bytes). Writes benchmarks/results/link_mac.{json,md} through
seat_common.results. For information only; no test asserts on it.
"""
from __future__ import annotations

import argparse
import hmac
import os
import time

import numpy as np


def _time(fn, n: int) -> tuple[float, float]:
    for _ in range(1000):
        fn()
    ts = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        ts[i] = clock() - t0
    return float(np.percentile(ts, 50) / 1e3), float(np.percentile(ts, 99) / 1e3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="calls per case [20000]")
    a = ap.parse_args()
    from seat_common.results import write_results
    from seat_hardware.protocol import (VERSION_V2, Command, CommandMode, Flag, Measurement,
                                        Status, pack, unpack)
    from seat_hardware.secure import DEVICE, HOST, KeyRing, SecureLink

    key = os.urandom(32)
    ring = KeyRing([key])
    frames = {
        "command": Command(123456, CommandMode.FORCE_N, 200.0, 0),
        "measurement": Measurement(123456, int(Flag.RUNNING | Flag.ACTIVE), 0, 9.8, 9.8, 0.01,
                                   100.0, 0.2, (0.0,) * 7, -10.0),
        "status": Status(123456, 1_000_000, int(Flag.RUNNING), 0, *range(13), 5, 0, 0),
    }
    try:
        from cryptography.hazmat.primitives import cmac, hashes
        from cryptography.hazmat.primitives import hmac as chmac
        from cryptography.hazmat.primitives.ciphers import algorithms
        import cryptography
        crypto = cryptography.__version__
    except ImportError:
        crypto = None
    rows, figures = [], {"n": a.n, "cryptography": crypto or "not installed"}
    for name, payload in frames.items():
        sender = SecureLink(ring, HOST if name == "command" else DEVICE, challenge=1)
        v2 = pack(payload, 1, 1, sender)
        signed = v2[:-12]
        cases = {"stdlib HMAC-SHA-256": lambda: hmac.digest(key, signed, "sha256")[:8]}
        if crypto:
            cm = cmac.CMAC(algorithms.AES(key))
            hm = chmac.HMAC(key, hashes.SHA256())

            def aes_cmac():
                c = cm.copy()
                c.update(signed)
                return c.finalize()[:8]

            def crypto_hmac():
                h = hm.copy()
                h.update(signed)
                return h.finalize()[:8]
            cases["cryptography AES-CMAC"] = aes_cmac
            cases["cryptography HMAC-SHA-256"] = crypto_hmac
        v1 = pack(payload, 1, 1)
        recv = SecureLink(ring, DEVICE if name == "command" else HOST, challenge=1)
        recv.locked = True
        decoded = unpack(v2, (VERSION_V2,))
        cases["v1 pack"] = lambda: pack(payload, 1, 1)
        cases["v2 pack + seal"] = lambda: pack(payload, 1, 1, sender)
        cases["v1 unpack"] = lambda: unpack(v1)
        cases["v2 unpack + MAC check"] = lambda: recv.authentic(unpack(v2, (VERSION_V2,)))
        assert recv.authentic(decoded)
        for case, fn in cases.items():
            sender.tx_fresh = 1                  # never near the end of the counter
            p50, p99 = _time(fn, a.n)
            rows.append({"frame": f"{name} ({len(signed)} B signed)", "case": case,
                         "p50 [us]": p50, "p99 [us]": p99})
            figures[f"{name}/{case}"] = {"p50_us": p50, "p99_us": p99,
                                         "signed_bytes": len(signed)}
            print(f"{name:12s} {case:28s} p50 {p50:7.2f} us  p99 {p99:7.2f} us", flush=True)
    write_results("link_mac", figures, rows, title="Protocol v2: MAC cost per frame",
                  notes="Each call timed on its own, one process, after 1000 warm-up calls. "
                        "The MAC is truncated to 64 bits in every case. 'v2 unpack + MAC "
                        "check' is what a receiver pays per frame before the freshness "
                        "check (a dictionary lookup and two integer compares).")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The bus log read back (seat_canopen.buslog): a log written with python-can's own
ASCWriter, with known SYNC times and RPDO latencies, gives those figures; frame sizes are
ISO 11898-1's (no ROS, no process)."""
from __future__ import annotations

import can
import numpy as np
import pytest

from seat_canopen.buslog import analyze_bus_log, frame_bits


def test_frame_bits_of_iso_11898_1():
    # SYNC: 0 data bytes, 44 + 3 bits; worst stuffing floor(33 / 4) = 8
    assert frame_bits(0) == (47, 55)
    # 8 data bytes: 108 + 3 = 111 bits, stuffing floor(97 / 4) = 24 -> 135 (the textbook
    # worst case of a standard frame)
    assert frame_bits(8) == (111, 135)
    assert frame_bits(8, extended=True) == (131, 131 + (54 + 64 - 1) // 4)


def _write(path, n_sync: int = 2000, lat_s: float = 0.0003, late_every: int = 0) -> None:
    w = can.ASCWriter(str(path))
    t0 = 1000.0
    for k in range(n_sync):
        t = t0 + k * 1e-3 + (2e-5 if k % 2 else -2e-5)       # +-20 us of jitter
        w.on_message_received(can.Message(timestamp=t, arbitration_id=0x080,
                                          is_extended_id=False, data=b""))
        w.on_message_received(can.Message(timestamp=t + 1e-4, arbitration_id=0x183,
                                          is_extended_id=False, data=bytes(8)))
        if late_every and k % late_every == 0:
            continue                                          # no answer in this period
        w.on_message_received(can.Message(timestamp=t + lat_s, arbitration_id=0x203,
                                          is_extended_id=False, data=bytes(6)))
    w.stop()


def test_load_jitter_and_latency_of_a_known_log(tmp_path):
    log = tmp_path / "bus.asc"
    _write(log, late_every=10)
    r = analyze_bus_log(log, applied_why=np.zeros(1999, dtype=int))
    assert r["frames"] == 2000 * 2 + 1800
    # per cycle: SYNC 47 + TPDO 111 + 0.9 RPDO (47 + 48 = 95)
    assert r["per_cycle"]["bits_nominal"] == pytest.approx(47 + 111 + 0.9 * 95, abs=0.2)
    assert r["load_max"]["nominal"] == pytest.approx((47 + 111 + 0.9 * 95) * 1000 / 1e6,
                                                     rel=0.01)
    assert r["sync"]["period_ms_mean"] == pytest.approx(1.0, abs=1e-3)
    assert r["sync"]["jitter_ms_max"] == pytest.approx(0.04, abs=2e-3)
    lat = r["sync_to_rpdo"]
    assert lat["count"] == lat["periods_with_rpdo"] == 1800
    assert lat["p50_ms"] == pytest.approx(0.3, abs=2e-3)
    assert lat["applied_fresh"] == 1999


def test_an_empty_log_is_an_error_naming_it(tmp_path):
    log = tmp_path / "empty.asc"
    can.ASCWriter(str(log)).stop()
    with pytest.raises(ValueError, match="empty.asc"):
        analyze_bus_log(log)

"""The bus log of a CANopen run, read back (no ROS): bus load, SYNC jitter, SYNC-to-RPDO
latency (``seatstack analyze``; docs/hardware.md, "CANopen").

The log is any file python-can's :class:`can.LogReader` opens (the hub writes Vector ASC);
its timestamps are the hub's, taken as it forwards each frame [s].

Bits per frame on the wire (ISO 11898-1, classical CAN): a base-format data frame of ``n``
data bytes is 44 + 8 n bits plus 3 bits of interframe space, and bit stuffing adds at most
``floor((34 + 8 n - 1) / 4)`` (the stuffed fields: start of frame to CRC); an extended-format
frame 64 + 8 n + 3, stuffing at most ``floor((54 + 8 n - 1) / 4)``. The load is reported
without stuffing (nominal) and with the worst case.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["frame_bits", "read_log", "analyze_bus_log", "SYNC_ID"]

SYNC_ID = 0x080


def frame_bits(dlc: int, extended: bool = False) -> tuple[int, int]:
    """``(nominal, worst)`` bits of one data frame on the wire, interframe space included."""
    if extended:
        return 67 + 8 * dlc, 67 + 8 * dlc + (54 + 8 * dlc - 1) // 4
    return 47 + 8 * dlc, 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Every data frame of the log: ``t`` [s], ``id``, ``dlc``, ``ext`` (n,) arrays."""
    import can
    t, ids, dlc, ext = [], [], [], []
    for m in can.LogReader(str(path)):
        if m.is_error_frame:
            continue
        t.append(m.timestamp)
        ids.append(m.arbitration_id)
        dlc.append(m.dlc)
        ext.append(m.is_extended_id)
    return dict(t=np.asarray(t, dtype=float), id=np.asarray(ids, dtype=np.int64),
                dlc=np.asarray(dlc, dtype=np.int64), ext=np.asarray(ext, dtype=bool))


def _pct(x: np.ndarray, q: float) -> float | None:
    return float(np.percentile(x, q)) if x.size else None


def analyze_bus_log(path: str | Path, bitrate: float = 1e6, rate_hz: float = 1000.0,
                    rpdo_id: int = 0x203, applied_why: np.ndarray | None = None) -> dict:
    """Bus load per second, SYNC period and jitter, SYNC-to-RPDO latency [ms].

    ``applied_why``: the reason codes of /seat/applied (the bag), to compare: a step is
    fresh on the drive when the RPDO answering its sample arrived before the next SYNC,
    so the SYNC periods with an RPDO in them should count the fresh steps.
    Raises ValueError naming the file if it holds no frame."""
    f = read_log(path)
    if f["t"].size == 0:
        raise ValueError(f"bus log {str(path)!r} holds no frame")
    t, ids, dlc, ext = f["t"], f["id"], f["dlc"], f["ext"]
    bits = np.array([frame_bits(int(n), bool(e)) for n, e in zip(dlc, ext)])
    sec = np.floor(t - t[0]).astype(np.int64)
    n_s = int(sec[-1]) + 1
    nominal = np.bincount(sec, weights=bits[:, 0], minlength=n_s) / bitrate
    worst = np.bincount(sec, weights=bits[:, 1], minlength=n_s) / bitrate
    frames = np.bincount(sec, minlength=n_s)
    sync_t = t[ids == SYNC_ID]
    period = np.diff(sync_t) * 1e3
    dt_ms = 1e3 / rate_hz
    dev = np.abs(period - dt_ms)
    # SYNC-to-RPDO: the first RPDO after each SYNC, before the next one
    rp_t = t[ids == rpdo_id]
    lat, in_time = [], 0
    if sync_t.size and rp_t.size:
        j = np.searchsorted(rp_t, sync_t, side="right")
        nxt = np.append(sync_t[1:], math.inf)
        for s, i, e in zip(sync_t, j, nxt):
            if i < rp_t.size and rp_t[i] < e:
                lat.append(rp_t[i] - s)
                in_time += 1
    lat = np.asarray(lat) * 1e3
    per_cycle = {}
    if sync_t.size:
        span = (sync_t[0], sync_t[-1])
        inside = (t >= span[0]) & (t < span[1])
        cyc = max(sync_t.size - 1, 1)
        per_cycle = dict(frames=float(np.sum(inside)) / cyc,
                         bits_nominal=float(np.sum(bits[inside, 0])) / cyc,
                         bits_worst=float(np.sum(bits[inside, 1])) / cyc)
    out = dict(
        file=str(path), frames=int(t.size), duration_s=float(t[-1] - t[0]),
        bitrate=float(bitrate),
        load_per_second=dict(nominal=[round(float(x), 4) for x in nominal],
                             worst=[round(float(x), 4) for x in worst],
                             frames=[int(x) for x in frames]),
        load_max=dict(nominal=float(nominal.max()), worst=float(worst.max())),
        per_cycle=per_cycle,
        sync=dict(count=int(sync_t.size),
                  period_ms_mean=float(period.mean()) if period.size else None,
                  period_ms_std=float(period.std()) if period.size else None,
                  jitter_ms_p50=_pct(dev, 50), jitter_ms_p99=_pct(dev, 99),
                  jitter_ms_max=float(dev.max()) if dev.size else None),
        sync_to_rpdo=dict(count=int(lat.size), p50_ms=_pct(lat, 50), p99_ms=_pct(lat, 99),
                          max_ms=float(lat.max()) if lat.size else None,
                          periods_with_rpdo=int(in_time)),
    )
    if applied_why is not None:
        fresh = int(np.sum(np.asarray(applied_why) == 0))
        out["sync_to_rpdo"]["applied_fresh"] = fresh
        out["sync_to_rpdo"]["applied_steps"] = int(np.asarray(applied_why).size)
    return out

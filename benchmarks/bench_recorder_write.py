"""The recorder's bag write path: per message, and in batches through the mcap seam.

Run:  .venv/bin/python benchmarks/bench_recorder_write.py [--messages 60000]

The recorder writes ~6000 messages/s (six 1 kHz topics). Per message, ``BagWriter.write``
costs ~14-24 us of CPU on the 2-core bench box (``mcap``'s ``Writer.add_message`` is ~15 us
of it); ``BagWriter.write_many`` without its batch seam (message by message through
``McapFile.write``) saves the per-message checks; with it
(:func:`seat_common.bag.writer.append_messages`: one packed record header per message, the
counters once per batch) it is ~4 us. The script first checks that the three give
byte-identical files, then times them (best of 3). No test asserts on these timings.
"""
from __future__ import annotations

import argparse
import hashlib
import tempfile
import time
from pathlib import Path

from seat_common.bag import BagWriter


def _batches(n: int, topics: int = 6, batch: int = 20):
    t0 = 1_797_000_000_000_000_000
    data = bytes(330)
    k = 0
    while k < n:
        for topic in range(topics):
            m = min(batch, n - k)
            if m <= 0:
                break
            log = [t0 + (k + i) * 166_666 for i in range(m)]
            yield topic, [data] * m, log, log, [(k + i) // topics + 1 for i in range(m)]
            k += m


def _write(path: Path, n: int, how: str) -> float:
    w = BagWriter(path, fsync=False, chunk_duration_s=0.5)
    w.open()
    ids = [w.add_topic(f"/t{i}", "sensor_msgs/msg/Imu") for i in range(6)]
    if how == "write_many_by_message":
        w._file._batch_seam_ok = False       # the fallback: McapFile.write per message
    c0 = time.process_time()
    for topic, datas, log, pub, seq in _batches(n):
        if how == "write":
            for d, lt, pt, sq in zip(datas, log, pub, seq):
                w.write(ids[topic], d, lt, pt, sq)
        else:
            w.write_many(ids[topic], datas, log, pub, seq)
    dt = time.process_time() - c0
    w.close()
    return dt


def _digest(bag_dir: Path) -> str:
    h = hashlib.sha1()
    for f in sorted(bag_dir.iterdir()):
        h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=60000)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_write_"))
    kinds = ("write", "write_many_by_message", "write_many")
    ref = None
    for how in kinds:
        (tmp / how).mkdir()
        _write(tmp / how / "bag", 20000, how)     # same bag name: same metadata
        got = _digest(tmp / how / "bag")
        ref = ref or got
        print(f"{how:<22} byte-identical to BagWriter.write: {got == ref}")
    for how in kinds:
        best = min(_write(tmp / f"t_{how}_{r}", args.messages, how) for r in range(3))
        us = best / args.messages * 1e6
        print(f"{how:<22} {us:6.2f} us/message CPU -> {us * 6000 / 1e4:5.1f} % of one core "
              "at 6000 messages/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

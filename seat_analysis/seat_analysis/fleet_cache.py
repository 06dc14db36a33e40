"""The fleet analysis' cache: a run whose bag has not changed is not read again.

A run's summary (:func:`.fleet_run.summarize_run`) is stored under a key made of

* every file the job reads, by its path inside the run: for each ``.mcap`` file its size,
  ``mtime_ns`` and the SHA-256 of its MCAP summary section (from the footer's
  ``summary_start`` to the end: the chunk indexes, statistics, channels; a few bytes per
  chunk); for ``metadata.yaml`` and the run's ``params.yaml`` the SHA-256 of the text;
  the monitor's ``comfort/`` bag the same way;
* the options that change the numbers (:class:`.fleet_run.FleetOptions`: gravity, fs,
  topic remap) and the code version (:func:`code_version`: a hash of the source of every
  module that computes them).

So a bag rewritten, recovered, touched or with a new file invalidates its entry; so does a
changed option or a changed analysis code. Computing a key reads a few kB per file, never
the messages. What it cannot see: a data chunk changed in place with the same size, the
same ``mtime_ns`` and the same summary (nothing a recorder or ``bag recover`` does).

The cache is one JSON file (``fleet_cache.json`` in ``--out``, or in ``--cache DIR``),
written only by the client, atomically (a temporary file renamed over it). It holds the
entries of the last analysis: runs not part of it are dropped. Failed runs are not cached.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import os
import struct
from dataclasses import asdict
from pathlib import Path

from .extract import find_bag_dir
from .fleet_run import FleetOptions

__all__ = ["FleetCache", "run_key", "code_version", "CACHE_FILE", "CACHE_SCHEMA"]

CACHE_FILE = "fleet_cache.json"
CACHE_SCHEMA = "seatstack.fleet_cache/1"
_MAGIC_LEN = 8
_FOOTER_LEN = 1 + 8 + 8 + 8 + 4        # opcode, length, summary_start, offset start, crc
_TAIL_BYTES = 64 * 1024                # hashed instead when a file has no summary section
_MAX_SUMMARY_BYTES = 64 * 1024 * 1024

#: Modules whose source decides a run's numbers (their hash is the code version).
CODE_MODULES = (
    "seat_analysis.fleet_run", "seat_analysis.extract", "seat_analysis.fastbag",
    "seat_analysis.metrics", "seat_analysis.scenario", "seat_analysis.timing",
    "seat_control.comfort.metrics", "seat_control.comfort.weighting",
    "seat_control.comfort.grid", "seat_control.comfort.bands", "seat_common.cdr",
    "seat_common.bag.reader", "seat_common.bag._files", "seat_common.bag.metadata",
)


def code_version() -> str:
    """SHA-256 (first 16 hex digits) of the source of :data:`CODE_MODULES`."""
    h = hashlib.sha256()
    for name in CODE_MODULES:
        path = Path(importlib.import_module(name).__file__)
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _summary_hash(path: Path, size: int) -> str:
    """SHA-256 of the MCAP summary section of ``path`` (or of its tail, if it has none)."""
    with open(path, "rb") as fh:
        start = None
        if size >= 2 * _MAGIC_LEN + _FOOTER_LEN:
            fh.seek(size - _MAGIC_LEN - _FOOTER_LEN)
            foot = fh.read(_FOOTER_LEN)
            if foot[0] == 0x02:
                (summary_start,) = struct.unpack_from("<Q", foot, 9)
                if 0 < summary_start < size and size - summary_start <= _MAX_SUMMARY_BYTES:
                    start = summary_start
        if start is None:
            start = max(0, size - _TAIL_BYTES)
        fh.seek(start)
        return hashlib.sha256(fh.read(size - start)).hexdigest()


def _file_entry(path: Path, rel: str) -> dict:
    st = path.stat()
    entry = {"file": rel, "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    if path.suffix == ".mcap":
        entry["summary_sha256"] = _summary_hash(path, st.st_size)
    else:
        entry["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return entry


def _bag_entries(bag_dir: Path, base: Path) -> list[dict]:
    out = []
    if not bag_dir.is_dir():
        return out
    for p in sorted(bag_dir.iterdir()):
        if p.is_file() and (p.suffix == ".mcap" or p.name == "metadata.yaml"):
            out.append(_file_entry(p, p.relative_to(base).as_posix()))
    return out


def run_key(run_path: str | Path, options: FleetOptions) -> str:
    """The cache key of a run for these options (see the module doc); hex SHA-256.

    Raises
    ------
    OSError
        If a file vanishes while it is looked at (the run is then analysed, and fails).
    """
    base = Path(run_path)
    bag_dir = find_bag_dir(base)
    files = _bag_entries(bag_dir, base)
    if bag_dir != base:                     # a run directory: params.yaml and comfort/
        params = base / "params.yaml"
        if params.is_file():
            files.append(_file_entry(params, "params.yaml"))
        files += _bag_entries(base / "comfort", base)
    doc = {"files": files, "options": asdict(options)}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


class FleetCache:
    """Run summaries by :func:`run_key`, in one JSON file.

    ``get(key)`` returns a stored summary or None; ``put(key, name, summary)`` records one
    for this analysis; ``save()`` writes the file with the entries of this analysis (the
    ones got or put), atomically. ``hits`` and ``misses`` count the ``get`` calls.
    """

    def __init__(self, path: str | Path | None) -> None:
        self.path = None if path is None else Path(path)
        self.old: dict[str, dict] = {}
        self.new: dict[str, dict] = {}
        self.hits = self.misses = 0
        self.note: str | None = None
        if self.path is not None and self.path.is_file():
            try:
                doc = json.loads(self.path.read_text())
                if doc.get("schema") == CACHE_SCHEMA:
                    self.old = dict(doc.get("entries") or {})
                else:
                    self.note = f"cache {self.path} has another schema; it is rebuilt"
            except (OSError, ValueError, AttributeError) as exc:
                self.note = f"cache {self.path} cannot be read ({exc}); it is rebuilt"

    def get(self, key: str) -> dict | None:
        e = self.old.get(key) or self.new.get(key)
        if e is None or not isinstance(e.get("summary"), dict):
            self.misses += 1
            return None
        self.hits += 1
        self.new[key] = e
        return e["summary"]

    def put(self, key: str, name: str, summary: dict) -> None:
        self.new[key] = {"run": name, "summary": summary}

    def save(self) -> Path | None:
        if self.path is None:
            return None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"schema": CACHE_SCHEMA, "entries": self.new},
                                  sort_keys=True))
        os.replace(tmp, self.path)
        return self.path

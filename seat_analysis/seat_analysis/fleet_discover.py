"""Find the runs of a fleet: directories searched recursively, and globs.

A *run* is a ``seatstack run`` directory (it holds ``graph/``) or any rosbag2 MCAP
directory (it holds ``.mcap`` files or ``metadata.yaml``). Under a directory that is not a
run itself, every run is found at any depth; the search does not go into a run (its
``graph/`` and ``comfort/`` bags are part of it). A glob (``'fleet/*/2026-12-2?'``,
``'fleet/**/seat=12'``, quoted so that this program expands it, ``**`` at any depth) is
expanded in sorted order, and each match is taken as a run or searched as a directory.
"""
from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path

from seat_common.errors import BagError

__all__ = ["RunRef", "discover", "is_run", "is_glob", "selects_fleet"]


@dataclass(frozen=True)
class RunRef:
    """A run found: its ``path`` (as given or found below an input) and its ``name``
    (that path as text, unique in a fleet)."""

    path: Path
    name: str


def is_glob(text: str) -> bool:
    """Whether ``text`` is a pattern (has ``*``, ``?`` or ``[``) and not an existing path."""
    return glob.has_magic(text) and not os.path.exists(text)


def is_run(path: Path) -> bool:
    """A ``seatstack run`` directory or a rosbag2 MCAP directory."""
    if not path.is_dir():
        return False
    if (path / "graph").is_dir() or (path / "metadata.yaml").is_file():
        return True
    try:
        return any(p.suffix == ".mcap" for p in path.iterdir())
    except OSError:
        return False


def selects_fleet(inputs: list[str]) -> bool:
    """Whether the inputs ask for a fleet analysis: a glob, or a directory that is not a
    run itself (otherwise ``seatstack analyze`` writes its per-bag report)."""
    return any(is_glob(s) or (Path(s).is_dir() and not is_run(Path(s))) for s in inputs)


def _walk(root: Path) -> list[Path]:
    found = []
    for dirpath, dirnames, _files in os.walk(root, followlinks=False):
        here = Path(dirpath)
        if here != root and is_run(here):
            found.append(here)
            dirnames[:] = []                # a run's bags are part of it
            continue
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
    return sorted(found)


def _refs_under(root: Path) -> list[RunRef]:
    return [RunRef(p, p.as_posix()) for p in _walk(root)]


def discover(inputs: list[str]) -> list[RunRef]:
    """Every run of the inputs, once each (by resolved path), in input order then sorted.

    Raises
    ------
    BagError
        An input that does not exist (and is not a glob), a glob that matches nothing, or an
        input under which no run is found.
    """
    refs: list[RunRef] = []
    seen: set[Path] = set()
    for text in inputs:
        if is_glob(text):
            matches = sorted(glob.glob(text, recursive=True))
            if not matches:
                raise BagError(f"{text!r} matches nothing (a glob is expanded here: quote it "
                               "so that the shell does not)")
            found = []
            for m in matches:
                p = Path(m)
                if is_run(p):
                    found.append(RunRef(p, p.as_posix()))
                elif p.is_dir():
                    found += _refs_under(p)
        else:
            p = Path(text)
            if not p.exists():
                raise BagError(f"bag {text!r} does not exist")
            if is_run(p):
                found = [RunRef(p, p.as_posix())]
            elif p.is_dir():
                found = _refs_under(p)
            else:
                raise BagError(f"{text!r} is a file, not a run or bag directory (give the "
                               "directory that holds it)")
        if not found:
            raise BagError(f"no run found in {text!r} (a run is a `seatstack run` directory "
                           "or a rosbag2 MCAP directory)")
        for r in found:
            key = r.path.resolve()
            if key not in seen:
                seen.add(key)
                refs.append(r)
    return refs

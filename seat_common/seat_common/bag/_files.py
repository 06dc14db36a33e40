"""Finding and checking the storage files of a bag directory (shared by info, reader, recover)."""
from __future__ import annotations

import os
import re
import struct
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.summary import Summary

from ..errors import BagError
from .metadata import METADATA_FILE, STATE_KEY, BagMetadata, read_metadata

__all__ = ["bag_files", "read_summary", "recorder_was_killed", "recover_hint", "MAGIC"]

MAGIC = b"\x89MCAP0\r\n"
_INDEX_RE = re.compile(r"_(\d+)\.mcap$")


def recover_hint(bag_dir: Path) -> str:
    return f"run `seatstack bag recover {bag_dir}` to rebuild it"


def _order(path: Path) -> tuple[int, str]:
    match = _INDEX_RE.search(path.name)
    return (int(match.group(1)) if match else -1, path.name)


def bag_files(bag_dir: str | os.PathLike[str]) -> list[Path]:
    """The ``.mcap`` files of ``bag_dir`` in split order (``_0``, ``_1``, ... ``_10``).

    Raises
    ------
    BagError
        If ``bag_dir`` does not exist, is not a directory or holds no ``.mcap`` file.
    """
    path = Path(bag_dir)
    if not path.exists():
        raise BagError(f"bag directory {path} does not exist; check the path") from None
    if not path.is_dir():
        raise BagError(f"{path} is not a bag directory (pass the directory that holds "
                       f"{METADATA_FILE} and the .mcap files)") from None
    files = sorted((p for p in path.iterdir() if p.suffix == ".mcap" and p.is_file()),
                   key=_order)
    if not files:
        raise BagError(f"bag directory {path} holds no .mcap file; is it a rosbag2 MCAP bag?"
                       ) from None
    return files


def read_summary(path: Path, bag_dir: Path) -> Summary:
    """The summary section of a complete MCAP file.

    Raises
    ------
    BagError
        If the file is truncated or corrupt (no trailing magic, no footer, no summary); the
        message says to run ``seatstack bag recover``.
    """
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(len(MAGIC))
            if head != MAGIC:
                raise BagError(f"{path} is not an MCAP file (bad magic); remove it from the "
                               "bag directory") from None
            fh.seek(max(0, size - len(MAGIC)))
            tail = fh.read(len(MAGIC))
            if size < 2 * len(MAGIC) or tail != MAGIC:
                raise BagError(
                    f"{path} is truncated: it has no MCAP footer (the recorder was probably "
                    f"killed); {recover_hint(bag_dir)}") from None
            fh.seek(0)
            summary = SeekingReader(fh).get_summary()
    except (McapError, struct.error, ValueError, EOFError) as exc:
        if isinstance(exc, BagError):
            raise
        raise BagError(f"{path} is corrupt ({exc}); {recover_hint(bag_dir)}") from None
    except OSError as exc:
        raise BagError(f"cannot read {path}: {exc.strerror}") from None
    if summary is None or summary.statistics is None:
        raise BagError(f"{path} has no summary or statistics; {recover_hint(bag_dir)}"
                       ) from None
    return summary


def recorder_was_killed(bag_dir: Path) -> BagMetadata | None:
    """The provisional metadata if ``metadata.yaml`` says the bag is still being recorded."""
    if not (bag_dir / METADATA_FILE).exists():
        return None
    try:
        meta = read_metadata(bag_dir)
    except BagError:
        return None
    if meta.custom_data and meta.custom_data.get(STATE_KEY) == "recording":
        return meta
    return None

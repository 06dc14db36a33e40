"""Read a small numeric CSV table: the one parser behind measured roads and accelerometer logs.

Format
------
* UTF-8 text; a leading byte-order mark is not data (read as ``utf-8-sig``).
* Cells separated by a comma (spaces around it allowed) or, in a line without a comma, by
  blanks/tabs.
* Blank lines and lines starting with ``#`` (after leading blanks) are ignored everywhere.
* One optional header: the first other line is the header when none of its cells is a number.
  Its cells are returned as the column names, as written (their count is not checked: a
  blank-separated header splits names that contain blanks).
* Every other line is a data row of numbers (``float`` syntax, so ``nan`` and ``inf`` parse:
  finiteness is the caller's check), all rows with the same number of cells.

The reader knows no units: the caller's first column is typically time [s] or distance [m].
Each problem raises a :class:`CsvTableError` (a ``ValueError``) with a one-line message naming
the file and, for a bad row, its 1-based line number and the offending cell.
"""
from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

__all__ = ["CsvTable", "read_csv_table", "CsvTableError", "CsvFileError", "CsvValueError",
           "CsvColumnsError"]


class CsvTableError(ValueError):
    """A CSV table cannot be read; ``path``, ``line`` (1-based or None) name the place."""

    def __init__(self, message: str, *, path: str, line: int | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.line = line


class CsvFileError(CsvTableError):
    """The file cannot be opened or is not UTF-8 text.

    ``reason`` is ``"missing"``, ``"directory"``, ``"permission"``, ``"encoding"`` or
    ``"os"``; ``detail`` the operating system's message.
    """

    def __init__(self, message: str, *, path: str, reason: str, detail: str) -> None:
        super().__init__(message, path=path)
        self.reason = reason
        self.detail = detail


class CsvValueError(CsvTableError):
    """A data cell is not a number: ``value`` (the cell text) in 1-based ``column``."""

    def __init__(self, message: str, *, path: str, line: int, value: str, column: int) -> None:
        super().__init__(message, path=path, line=line)
        self.value = value
        self.column = column


class CsvColumnsError(CsvTableError):
    """A data row has ``found`` cells where ``expected`` were required."""

    def __init__(self, message: str, *, path: str, line: int, expected: int,
                 found: int) -> None:
        super().__init__(message, path=path, line=line)
        self.expected = expected
        self.found = found


class CsvTable(NamedTuple):
    """A parsed table.

    names : the header's cells, or None without a header.
    data : (n_rows, n_cols) float64 values, in the file's units (possibly NaN/Inf).
    lines : (n_rows,) the 1-based file line of each data row.
    """

    names: tuple[str, ...] | None
    data: np.ndarray
    lines: tuple[int, ...]


def _cells(line: str) -> list[str]:
    if "," in line:
        return [c.strip() for c in line.split(",")]
    return line.split()


def _number(cell: str) -> float | None:
    try:
        return float(cell)
    except ValueError:
        return None


#: (exception type, CsvFileError.reason, message), most specific first
_FILE_PROBLEMS = (
    (FileNotFoundError, "missing", "not found"),
    (IsADirectoryError, "directory", "is a directory, not a file"),
    (PermissionError, "permission", "permission denied"),
    (UnicodeDecodeError, "encoding", "is not a UTF-8 text file"),
    (OSError, "os", "cannot be read"),
)


def _read_text(name: str) -> str:
    try:
        with open(name, encoding="utf-8-sig") as fh:
            return fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        err = exc
    reason, what = next((r, w) for t, r, w in _FILE_PROBLEMS if isinstance(err, t))
    detail = getattr(err, "strerror", None) or str(err)
    suffix = f": {detail}" if reason == "os" else ""
    raise CsvFileError(f"CSV file {name!r} {what}{suffix}", path=name, reason=reason,
                       detail=detail)


def read_csv_table(path: str | os.PathLike, *, columns: int | None = None) -> CsvTable:
    """Read a numeric CSV table (format in the module notes).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    columns : int, optional
        Required number of cells in every data row. Default: as many as the first data row.

    Returns
    -------
    CsvTable
        ``data`` has shape ``(n_rows, columns)`` (``n_rows`` may be 0; without data rows
        and ``columns`` the width is the header's, or 0).

    Raises
    ------
    CsvFileError
        The file is missing, a directory, unreadable or not UTF-8 text.
    CsvColumnsError
        A data row has the wrong number of cells (checked before its values).
    CsvValueError
        A data cell is not a number.
    """
    name = os.fspath(path)
    text = _read_text(name)
    names: tuple[str, ...] | None = None
    rows: list[list[float]] = []
    lines: list[int] = []
    first = True
    for lineno, raw in enumerate(text.split("\n"), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = _cells(line)
        values = [_number(c) for c in cells]
        if first:
            first = False
            if all(v is None for v in values):
                names = tuple(cells)
                continue
        want = columns if columns is not None else (len(rows[0]) if rows else len(cells))
        if len(cells) != want:
            raise CsvColumnsError(f"{name} line {lineno}: expected {want} columns, got "
                                  f"{len(cells)}", path=name, line=lineno, expected=want,
                                  found=len(cells))
        for col, (cell, v) in enumerate(zip(cells, values), start=1):
            if v is None:
                raise CsvValueError(f"{name} line {lineno}: non-numeric cell {cell!r} in "
                                    f"column {col}", path=name, line=lineno, value=cell,
                                    column=col)
        rows.append(values)  # type: ignore[arg-type]
        lines.append(lineno)
    width = columns if columns is not None else (len(names) if names else 0)
    data = np.array(rows, dtype=np.float64) if rows else np.empty((0, width))
    return CsvTable(names, data, tuple(lines))

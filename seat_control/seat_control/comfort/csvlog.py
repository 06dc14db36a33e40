"""Read a CSV accelerometer log: time [s] and vertical acceleration [m/s^2].

Format
------
* Two columns per row: time [s], vertical acceleration [m/s^2].
* Separated by a comma, or by whitespace (spaces or tabs); a comma-separated row may also have
  spaces around the comma.
* An optional header row: the first non-blank, non-comment line is a header if none of its
  cells is a number. Blank lines and lines starting with ``#`` are ignored everywhere; a UTF-8
  byte-order mark is not data. (The parsing is :mod:`seat_common.csvtable`'s, shared with the
  measured road CSVs.)

Validation (each problem raises :class:`~seat_control.errors.ComfortInputError` with a one-line
message naming the file, the problem and, where it applies, the line number):

* the file is missing, is a directory, cannot be read or is not text;
* a row has other than 2 columns, or a value that is not a number, or is NaN or infinite;
* the time is not strictly increasing;
* the time step is not uniform: every step must be within 1 % (:data:`STEP_TOLERANCE`) of the
  median step;
* too few samples for the weighting: at least :data:`MIN_SAMPLES` rows, a sample rate
  ``1 / median step`` of at least 50 Hz (see :mod:`.weighting`) and a duration ``n / fs`` of at
  least 1 s (one running-RMS window, see :mod:`.metrics`).

The sample rate is ``(n - 1) / (t_last - t_first)``, the mean over the record (less sensitive
to rounded time stamps than any single step), rounded to 1e-9 Hz.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from seat_common.csvtable import (CsvColumnsError, CsvFileError, CsvValueError,
                                  read_csv_table)

from ..errors import ComfortInputError
from .metrics import TAU_S
from .weighting import MIN_FS_HZ

__all__ = ["AccelLog", "read_accel_csv", "STEP_TOLERANCE", "MIN_SAMPLES", "MIN_DURATION_S"]

#: Largest allowed relative deviation of a time step from the median step [-].
STEP_TOLERANCE = 0.01
#: Fewest data rows accepted.
MIN_SAMPLES = 50
#: Shortest record accepted [s] (one running-RMS window).
MIN_DURATION_S = TAU_S
#: CsvFileError.reason -> how the problem reads after "path: " ({} = OS message)
_FILE_PROBLEM = {"missing": "file not found", "directory": "is a directory, not a CSV file",
                 "permission": "permission denied", "encoding": "not a text (UTF-8) CSV file",
                 "os": "cannot be read ({})"}


class AccelLog(NamedTuple):
    """A validated accelerometer log.

    path : Path of the file.
    time_s : (n,) time stamps [s], strictly increasing and uniform within 1 %.
    accel_m_s2 : (n,) vertical acceleration [m/s^2], finite.
    fs_hz : sample rate [Hz].
    """

    path: Path
    time_s: np.ndarray
    accel_m_s2: np.ndarray
    fs_hz: float


def read_accel_csv(path) -> AccelLog:
    """Read and validate a two-column CSV of time [s] and vertical acceleration [m/s^2].

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.

    Returns
    -------
    log : AccelLog

    Raises
    ------
    ComfortInputError
        On any problem listed in the module notes; the message names the file.
    """
    p = Path(path)
    try:
        table = read_csv_table(p, columns=2)
    except CsvFileError as exc:
        raise ComfortInputError(f"{p}: {_FILE_PROBLEM[exc.reason].format(exc.detail)}") from None
    except CsvColumnsError as exc:
        raise ComfortInputError(
            f"{p}: line {exc.line}: expected 2 columns (time s, acceleration m/s^2), "
            f"found {exc.found}") from None
    except CsvValueError as exc:
        raise ComfortInputError(
            f"{p}: line {exc.line}: value {exc.value!r} is not a number") from None
    t, a = table.data[:, 0].copy(), table.data[:, 1].copy()   # [s], [m/s^2]
    lines = table.lines
    bad = np.flatnonzero(~(np.isfinite(t) & np.isfinite(a)))
    if bad.size:
        k = bad[0]
        raise ComfortInputError(
            f"{p}: line {lines[k]}: non-finite value ({float(t[k])!r}, {float(a[k])!r})")

    n = t.size
    if n == 0:
        raise ComfortInputError(f"{p}: no data rows (expected time s, acceleration m/s^2)")
    if n < MIN_SAMPLES:
        raise ComfortInputError(
            f"{p}: too few samples: {n} rows, need at least {MIN_SAMPLES} for the Wk weighting")
    dt = np.diff(t)
    nonpos = np.nonzero(dt <= 0.0)[0]
    if nonpos.size:
        k = nonpos[0] + 1
        raise ComfortInputError(
            f"{p}: line {lines[k]}: time {t[k]:g} s is not after the previous {t[k - 1]:g} s "
            "(time must be strictly increasing)")
    median = float(np.median(dt))
    off = np.nonzero(np.abs(dt - median) > STEP_TOLERANCE * median)[0]
    if off.size:
        k = off[0] + 1
        raise ComfortInputError(
            f"{p}: line {lines[k]}: non-uniform time axis: step {dt[k - 1]:g} s differs from "
            f"the median step {median:g} s by more than {STEP_TOLERANCE:.0%}")
    # Rounded to 1e-9 Hz so that float noise in the time stamps does not show (1000.0000000001).
    fs = round((n - 1) / float(t[-1] - t[0]), 9)
    if fs < MIN_FS_HZ:
        raise ComfortInputError(
            f"{p}: sample rate {fs:g} Hz is too low for the Wk weighting "
            f"(need at least {MIN_FS_HZ:g} Hz)")
    if n / fs < MIN_DURATION_S:
        raise ComfortInputError(
            f"{p}: too few samples: {n} rows = {n / fs:g} s at {fs:g} Hz, need at least "
            f"{MIN_DURATION_S:g} s ({math.ceil(MIN_DURATION_S * fs)} samples)")
    return AccelLog(p, t, a, fs)

"""Read a CSV accelerometer log: time [s] and vertical acceleration [m/s^2].

Format
------
* Two columns per row: time [s], vertical acceleration [m/s^2].
* Separated by a comma, or by whitespace (spaces or tabs); a comma-separated row may also have
  spaces around the comma.
* An optional header row: the first non-blank, non-comment line is a header if it does not
  parse as numbers. Blank lines and lines starting with ``#`` are ignored everywhere.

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


def _split(line: str) -> list[str]:
    if "," in line:
        return [field.strip() for field in line.split(",")]
    return line.split()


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
        text = p.read_text(encoding="utf-8-sig")   # a byte-order mark is not data
    except FileNotFoundError:
        raise ComfortInputError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise ComfortInputError(f"{p}: is a directory, not a CSV file") from None
    except PermissionError:
        raise ComfortInputError(f"{p}: permission denied") from None
    except UnicodeDecodeError:
        raise ComfortInputError(f"{p}: not a text (UTF-8) CSV file") from None
    except OSError as exc:
        raise ComfortInputError(f"{p}: cannot be read ({exc.strerror or exc})") from None

    times: list[float] = []
    accels: list[float] = []
    lines: list[int] = []
    seen_first = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = _split(line)
        try:
            values = [float(f) for f in fields]
        except ValueError:
            if not seen_first:  # header row
                seen_first = True
                continue
            bad = next(f for f in fields if not _is_float(f))
            raise ComfortInputError(
                f"{p}: line {lineno}: value {bad!r} is not a number") from None
        seen_first = True
        if len(values) != 2:
            raise ComfortInputError(
                f"{p}: line {lineno}: expected 2 columns (time s, acceleration m/s^2), "
                f"found {len(values)}")
        t, acc = values
        if not (math.isfinite(t) and math.isfinite(acc)):
            raise ComfortInputError(
                f"{p}: line {lineno}: non-finite value ({fields[0]}, {fields[1]})")
        times.append(t)
        accels.append(acc)
        lines.append(lineno)

    n = len(times)
    if n == 0:
        raise ComfortInputError(f"{p}: no data rows (expected time s, acceleration m/s^2)")
    if n < MIN_SAMPLES:
        raise ComfortInputError(
            f"{p}: too few samples: {n} rows, need at least {MIN_SAMPLES} for the Wk weighting")
    t = np.asarray(times)
    a = np.asarray(accels)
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


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True

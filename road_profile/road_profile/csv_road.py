"""A measured road profile read from a CSV file of (distance m, elevation m).

File format (see ``docs/road.md``):

* two columns per row, ``distance_m`` then ``elevation_m``, both in metres;
* cells separated by a comma (``0.25,0.0012``) or by blanks/tabs (``0.25  0.0012``);
* an optional header: the first non-blank line is skipped when none of its cells is a number;
* blank lines and lines starting with ``#`` are ignored; a UTF-8 byte-order mark is not data
  (the parsing is :mod:`seat_common.csvtable`'s, shared with the accelerometer logs);
* distances strictly increasing (they need not be uniform), at least 2 rows, every value
  finite, and ``|elevation| <= max_abs_elevation_m`` (1 m by default: a larger value is
  almost certainly a unit error such as millimetres).

Between rows the elevation is interpolated linearly. Outside ``[x_start_m, x_end_m]`` the
road raises :class:`RoadError` by default (``past_end="raise"``: no invented road), or holds
the first/last elevation (``past_end="hold"``). Distances within 1e-9 m of either end count as
inside, so rounding in ``v * k * dt`` never trips the check. Distances are used as given (not
re-based to 0) and elevations are not detrended.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from seat_common.csvtable import (CsvColumnsError, CsvFileError, CsvValueError,
                                  read_csv_table)

from .errors import RoadError

__all__ = ["MeasuredRoad", "PAST_END_MODES"]

#: Accepted values of ``past_end``.
PAST_END_MODES: tuple[str, ...] = ("raise", "hold")
_END_TOL_M = 1e-9
#: CsvFileError.reason -> how the problem reads after "road CSV 'path' " ({} = OS message)
_FILE_PROBLEM = {"missing": "not found", "directory": "is a directory, not a file",
                 "permission": "cannot be read: {}", "encoding": "is not a UTF-8 text file",
                 "os": "cannot be read: {}"}


class MeasuredRoad:
    """A road given by measured (distance, elevation) samples, linearly interpolated.

    Parameters
    ----------
    distances_m : (m,) array_like
        Distances [m], finite and strictly increasing, m >= 2.
    elevations_m : (m,) array_like
        Elevations [m], finite, ``|z| <= max_abs_elevation_m``.
    past_end : {"raise", "hold"}, optional
        Behaviour outside the measured range (see the module notes). Default ``"raise"``.
    max_abs_elevation_m : float, optional
        Plausibility limit on ``|z|`` [m]. Default 1.
    source : str, optional
        Name used in messages and :meth:`describe` (the file path for :meth:`from_csv`).

    Raises
    ------
    RoadError
        One line naming the source, the row and the problem.
    """

    def __init__(self, distances_m, elevations_m, *, past_end: str = "raise",
                 max_abs_elevation_m: float = 1.0, source: str = "<arrays>") -> None:
        self._init(distances_m, elevations_m, past_end, max_abs_elevation_m, source, None)

    def _init(self, distances_m, elevations_m, past_end: str, max_abs_elevation_m: float,
              source: str, lines: Sequence[int] | None) -> None:
        def where(i: int) -> str:
            return f"{source} line {lines[i]}" if lines is not None else f"{source} row {i}"

        if past_end not in PAST_END_MODES:
            raise RoadError(f"past_end must be one of {', '.join(PAST_END_MODES)}, "
                            f"got {past_end!r}")
        lim = max_abs_elevation_m
        if isinstance(lim, bool) or not isinstance(lim, (int, float)) or not (
                math.isfinite(lim) and lim > 0):
            raise RoadError(f"max_abs_elevation_m must be a finite number > 0 m, got {lim!r}")
        try:
            x = np.array(distances_m, dtype=np.float64)
            z = np.array(elevations_m, dtype=np.float64)
        except (TypeError, ValueError):
            raise RoadError(f"{source}: distances and elevations must be numeric") from None
        if x.ndim != 1 or z.shape != x.shape:
            raise RoadError(f"{source}: distances and elevations must be 1-D of equal length, "
                            f"got shapes {x.shape} and {z.shape}")
        if x.size < 2:
            raise RoadError(f"{source}: needs at least 2 rows (distance, elevation), "
                            f"got {x.size}")
        for arr, what in ((x, "distance"), (z, "elevation")):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise RoadError(f"{where(bad[0])}: {what} is {float(arr[bad[0]])!r} "
                                "(NaN/Inf not allowed)")
        step = np.diff(x)
        bad = np.flatnonzero(step <= 0.0)
        if bad.size:
            i = bad[0] + 1
            raise RoadError(f"{where(i)}: distance {float(x[i])!r} m is not greater than the "
                            f"previous {float(x[i - 1])!r} m (distances must be strictly "
                            "increasing)")
        bad = np.flatnonzero(np.abs(z) > lim)
        if bad.size:
            i = bad[0]
            raise RoadError(f"{where(i)}: elevation {float(z[i])!r} m exceeds the plausibility limit "
                            f"|z| <= {lim:g} m (is the file in mm?)")
        x.setflags(write=False)
        z.setflags(write=False)
        self._x, self._z = x, z
        self._past_end = past_end
        self._source = source

    @classmethod
    def from_csv(cls, path: str | os.PathLike, *, past_end: str = "raise",
                 max_abs_elevation_m: float = 1.0) -> MeasuredRoad:
        """Read a road from a CSV of (distance m, elevation m) rows.

        Parameters
        ----------
        path : str or os.PathLike
            The file (format in the module notes).
        past_end : {"raise", "hold"}, optional
            Behaviour outside the measured range. Default ``"raise"``.
        max_abs_elevation_m : float, optional
            Plausibility limit on ``|z|`` [m]. Default 1.

        Returns
        -------
        MeasuredRoad

        Raises
        ------
        RoadError
            One line naming the file, the line and the problem: missing or unreadable file,
            wrong column count, non-numeric cell, NaN/Inf, distances not strictly
            increasing, fewer than 2 rows, implausibly large elevation.
        """
        name = os.fspath(path)
        try:
            table = read_csv_table(name, columns=2)
        except CsvFileError as exc:
            what = _FILE_PROBLEM[exc.reason].format(exc.detail)
            raise RoadError(f"road CSV {name!r} {what}") from None
        except CsvColumnsError as exc:
            raise RoadError(f"{name} line {exc.line}: expected 2 columns (distance m, "
                            f"elevation m), got {exc.found}") from None
        except CsvValueError as exc:
            raise RoadError(str(exc)) from None
        xs, zs = table.data[:, 0], table.data[:, 1]
        lines = table.lines
        road = cls.__new__(cls)
        road._init(xs, zs, past_end, max_abs_elevation_m, name, lines)
        return road

    # ----------------------------------------------------------------------------- values
    @property
    def distances_m(self) -> np.ndarray:
        """(m,) measured distances [m] (read-only)."""
        return self._x

    @property
    def elevations_m(self) -> np.ndarray:
        """(m,) measured elevations [m] (read-only)."""
        return self._z

    @property
    def x_start_m(self) -> float:
        """First measured distance [m]."""
        return float(self._x[0])

    @property
    def x_end_m(self) -> float:
        """Last measured distance [m]."""
        return float(self._x[-1])

    @property
    def length_m(self) -> float:
        """Measured length ``x_end_m - x_start_m`` [m] (finite)."""
        return self.x_end_m - self.x_start_m

    @property
    def past_end(self) -> str:
        """``"raise"`` or ``"hold"``."""
        return self._past_end

    @property
    def source(self) -> str:
        """The file path (or ``"<arrays>"``)."""
        return self._source

    # ------------------------------------------------------------------------- evaluation
    def elevation_m(self, x_m: np.ndarray | float) -> np.ndarray:
        """Elevation at distances ``x_m`` by linear interpolation.

        Parameters
        ----------
        x_m : array_like, any shape
            Distances [m], finite.

        Returns
        -------
        ndarray, same shape as ``x_m``
            Elevation [m].

        Raises
        ------
        RoadError
            If a distance is not finite, or (``past_end="raise"``) lies outside
            ``[x_start_m, x_end_m]`` by more than 1e-9 m.
        """
        x = np.asarray(x_m, dtype=np.float64)
        if not np.all(np.isfinite(x)):
            raise RoadError("x_m must be finite distances in m (got NaN or Inf)")
        if self._past_end == "raise" and x.size:
            lo, hi = float(x.min()), float(x.max())
            if lo < self.x_start_m - _END_TOL_M or hi > self.x_end_m + _END_TOL_M:
                bad = lo if lo < self.x_start_m - _END_TOL_M else hi
                raise RoadError(f"x_m = {bad!r} m is outside the measured road {self._source} "
                                f"[{self.x_start_m:g}, {self.x_end_m:g}] m "
                                "(use past_end='hold' to hold the end values)")
        return np.asarray(np.interp(x, self._x, self._z))

    def describe(self) -> str:
        """One line: source, row count, range, RMS elevation and the past-end rule."""
        rms_mm = float(np.sqrt(np.mean(self._z**2))) * 1e3
        return (f"measured road {self._source}: {self._x.size} rows, "
                f"{self.x_start_m:g}..{self.x_end_m:g} m (length {self.length_m:g} m), "
                f"RMS {rms_mm:.2f} mm, past_end={self._past_end}")

    def __repr__(self) -> str:
        return (f"MeasuredRoad(<{self._x.size} rows from {self._source}>, "
                f"past_end={self._past_end!r})")

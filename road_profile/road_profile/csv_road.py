"""A measured road profile read from a CSV file of (distance m, elevation m).

File format (see ``docs/road.md``):

* two columns per row, ``distance_m`` then ``elevation_m``, both in metres;
* cells separated by a comma (``0.25,0.0012``) or by blanks/tabs (``0.25  0.0012``);
* an optional header: the first non-blank line is skipped when none of its cells is a number;
* blank lines and lines starting with ``#`` are ignored; a UTF-8 byte-order mark is not data
  (the parsing is :mod:`seat_common.csvtable`'s, shared with the accelerometer logs);
* distances strictly increasing (they need not be uniform), at least 2 rows, every value
  finite;
* plausible by its slope, whatever its level (a real route climbs hills: a 6 % grade over
  100 m rises 6 m): over any stretch of at least 1 m the grade is at most ``max_grade_pct``
  (35 % by default, the steepest public streets), and between two rows the road may jump by
  at most ``max_step_m`` (0.3 m, a high kerb) more than that grade allows. A file in
  millimetres fails the first rule (every slope reads 1000 times too steep).

Between rows the elevation is interpolated linearly. Outside ``[x_start_m, x_end_m]`` the
road raises :class:`RoadError` by default (``past_end="raise"``: no invented road), or holds
the first/last elevation (``past_end="hold"``). Distances within 1e-9 m of either end count as
inside, so rounding in ``v * k * dt`` never trips the check. Distances are used as given (not
re-based to 0) and elevations are not detrended.

Road events (:mod:`.events`: speed humps, potholes, steps) are added on top of the
interpolated profile. They come from the ``events`` argument and from comment lines of the
file of the form ``# event: SPEC`` (``#``, optional blanks, ``event:`` in any case, then one
spec or several joined with ``;``), e.g. ``# event: hump:circular:h=0.075,l=3.7@100``; the
file's events come first. Other comment lines stay comments. An event's ``at_m`` is a
distance in the file's own coordinate (the first column), and must lie within the measured
range (to 1e-9 m): an event the drive can never reach is refused, naming it. Past the end
with ``past_end="hold"`` the events still apply (a step's new level holds on).
"""
from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Sequence

import numpy as np

from seat_common.csvtable import (CsvColumnsError, CsvFileError, CsvValueError,
                                  read_csv_table)

from .errors import RoadError
from .events import RoadEvent, event_elevation, format_event, format_events, parse_events
from .terrain import MAX_GRADE_PCT

__all__ = ["MeasuredRoad", "PAST_END_MODES", "MAX_STEP_M", "GRADE_BASELINE_M"]

#: Accepted values of ``past_end``.
PAST_END_MODES: tuple[str, ...] = ("raise", "hold")
_END_TOL_M = 1e-9
#: Largest jump of the road between two rows beyond what the grade limit allows [m].
MAX_STEP_M = 0.3
#: Shortest stretch over which the grade limit is checked [m].
GRADE_BASELINE_M = 1.0
#: CsvFileError.reason -> how the problem reads after "road CSV 'path' " ({} = OS message)
_FILE_PROBLEM = {"missing": "not found", "directory": "is a directory, not a file",
                 "permission": "cannot be read: {}", "encoding": "is not a UTF-8 text file",
                 "os": "cannot be read: {}"}
#: a comment line that holds road events: ``# event: SPEC[; SPEC...]``
_EVENT_LINE = re.compile(r"#\s*event\s*:(.*)", re.IGNORECASE)


class MeasuredRoad:
    """A road given by measured (distance, elevation) samples, linearly interpolated.

    Parameters
    ----------
    distances_m : (m,) array_like
        Distances [m], finite and strictly increasing, m >= 2.
    elevations_m : (m,) array_like
        Elevations [m], finite, plausible by slope (module notes).
    past_end : {"raise", "hold"}, optional
        Behaviour outside the measured range (see the module notes). Default ``"raise"``.
    max_grade_pct : float, optional
        Plausibility limit of the grade over any stretch of >= 1 m [%]. Default 35.
    max_step_m : float, optional
        Plausibility limit of a jump between two rows [m]. Default 0.3.
    source : str, optional
        Name used in messages and :meth:`describe` (the file path for :meth:`from_csv`).
    events : iterable of SpeedHump, Pothole, Step or spec strings, optional
        Road events added on top (:mod:`road_profile.events`), each starting within the
        measured range. Default ``()``.

    Raises
    ------
    RoadError
        One line naming the source, the row (or the event) and the problem.
    """

    def __init__(self, distances_m, elevations_m, *, past_end: str = "raise",
                 max_grade_pct: float = MAX_GRADE_PCT, max_step_m: float = MAX_STEP_M,
                 source: str = "<arrays>",
                 events: Iterable[RoadEvent | str] | str = ()) -> None:
        self._init(distances_m, elevations_m, past_end, (max_grade_pct, max_step_m), source,
                   None, parse_events(events))

    def _init(self, distances_m, elevations_m, past_end: str, limits: tuple[float, float],
              source: str, lines: Sequence[int] | None,
              events: tuple[RoadEvent, ...] = (),
              event_lines: Sequence[int] | None = None) -> None:
        def where(i: int) -> str:
            return f"{source} line {lines[i]}" if lines is not None else f"{source} row {i}"

        if past_end not in PAST_END_MODES:
            raise RoadError(f"past_end must be one of {', '.join(PAST_END_MODES)}, "
                            f"got {past_end!r}")
        for name, lim in zip(("max_grade_pct", "max_step_m"), limits):
            if isinstance(lim, bool) or not isinstance(lim, (int, float)) or not (
                    math.isfinite(lim) and lim > 0):
                raise RoadError(f"{name} must be a finite number > 0, got {lim!r}")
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
        implausible = _implausible(x, z, limits[0] / 100.0, limits[1])
        if implausible is not None:
            i, j = implausible
            dz, dx = float(z[j] - z[i]), float(x[j] - x[i])
            raise RoadError(f"{where(j)}: the road {'rises' if dz > 0 else 'falls'} "
                            f"{abs(dz):.4g} m over {dx:.4g} m from {where(i).split()[-2]} "
                            f"{where(i).split()[-1]} ({100 * abs(dz) / dx:.4g} % grade), "
                            f"beyond the plausibility limits ({limits[0]:g} % over "
                            f"{GRADE_BASELINE_M:g} m, a step of {limits[1]:g} m; is the file "
                            "in mm?)")
        for i, ev in enumerate(events):
            if not x[0] - _END_TOL_M <= ev.at_m <= x[-1] + _END_TOL_M:
                at = (f"{source} line {event_lines[i]}" if event_lines is not None
                      and i < len(event_lines) else source)
                raise RoadError(f"{at}: road event {format_event(ev)!r} starts at "
                                f"{ev.at_m!r} m, outside the measured road "
                                f"[{float(x[0]):g}, {float(x[-1]):g}] m")
        x.setflags(write=False)
        z.setflags(write=False)
        self._x, self._z = x, z
        self._past_end = past_end
        self._source = source
        self._events = events

    @classmethod
    def from_csv(cls, path: str | os.PathLike, *, past_end: str = "raise",
                 max_grade_pct: float = MAX_GRADE_PCT, max_step_m: float = MAX_STEP_M,
                 events: Iterable[RoadEvent | str] | str = ()) -> MeasuredRoad:
        """Read a road from a CSV of (distance m, elevation m) rows, and its ``# event:``
        lines.

        Parameters
        ----------
        path : str or os.PathLike
            The file (format in the module notes).
        past_end : {"raise", "hold"}, optional
            Behaviour outside the measured range. Default ``"raise"``.
        max_grade_pct, max_step_m : float, optional
            Plausibility limits by slope (module notes): 35 % and 0.3 m.
        events : iterable of SpeedHump, Pothole, Step or spec strings, optional
            Road events added after the file's own ``# event:`` lines. Default ``()``.

        Returns
        -------
        MeasuredRoad

        Raises
        ------
        RoadError
            One line naming the file, the line and the problem: missing or unreadable file,
            wrong column count, non-numeric cell, NaN/Inf, distances not strictly
            increasing, fewer than 2 rows, an implausible slope, a bad ``# event:``
            spec, an event outside the measured range.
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
        file_events, event_lines = _file_events(name)
        road = cls.__new__(cls)
        road._init(xs, zs, past_end, (max_grade_pct, max_step_m), name, lines,
                   file_events + parse_events(events), event_lines)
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

    @property
    def events(self) -> tuple[RoadEvent, ...]:
        """The road events on top of the profile (the file's first, then the argument's)."""
        return self._events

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
            Elevation [m]: the interpolated profile plus the events.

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
        z = np.asarray(np.interp(x, self._x, self._z))
        if self._events:
            z = z + event_elevation(self._events, x)
        return z

    def describe(self) -> str:
        """One line: source, row count, range, RMS elevation (of the rows), the past-end rule
        and the events if any."""
        rms_mm = float(np.sqrt(np.mean(self._z**2))) * 1e3
        events = f", events: {format_events(self._events)}" if self._events else ""
        return (f"measured road {self._source}: {self._x.size} rows, "
                f"{self.x_start_m:g}..{self.x_end_m:g} m (length {self.length_m:g} m), "
                f"RMS {rms_mm:.2f} mm, past_end={self._past_end}{events}")

    def __repr__(self) -> str:
        return (f"MeasuredRoad(<{self._x.size} rows from {self._source}>, "
                f"past_end={self._past_end!r})")


def _implausible(x: np.ndarray, z: np.ndarray, max_grade: float, max_step_m: float
                 ) -> tuple[int, int] | None:
    """The first pair of rows (i, j) whose slope is implausible, else None: a stretch of at
    least :data:`GRADE_BASELINE_M` steeper than ``max_grade`` [-], or two neighbouring rows
    whose jump exceeds what that grade allows by more than ``max_step_m`` [m]."""
    dx, dz = np.diff(x), np.diff(z)
    bad = np.flatnonzero(np.abs(dz) > max_grade * dx + max_step_m)
    first = (int(bad[0]), int(bad[0]) + 1) if bad.size else None
    j = np.searchsorted(x, x + GRADE_BASELINE_M - 1e-12)          # first row >= 1 m on
    i = np.flatnonzero(j < x.size)
    j = j[i]
    steep = np.flatnonzero(np.abs(z[j] - z[i]) > max_grade * (x[j] - x[i]))
    if steep.size:
        pair = (int(i[steep[0]]), int(j[steep[0]]))
        if first is None or pair[1] < first[1]:
            first = pair
    return first


def _file_events(name: str) -> tuple[tuple[RoadEvent, ...], list[int]]:
    """The events of the ``# event:`` lines of a road CSV that read_csv_table has already
    read (so the file exists and is UTF-8), and the 1-based line of each."""
    with open(name, encoding="utf-8-sig") as fh:
        text = fh.read()
    events: list[RoadEvent] = []
    lines: list[int] = []
    for lineno, raw in enumerate(text.split("\n"), start=1):
        m = _EVENT_LINE.fullmatch(raw.strip())
        if m is None:
            continue
        try:
            found = parse_events(m.group(1))
        except RoadError as exc:
            raise RoadError(f"{name} line {lineno}: {exc}") from None
        if not found:
            raise RoadError(f"{name} line {lineno}: '# event:' holds no road event spec")
        events.extend(found)
        lines.extend([lineno] * len(found))
    return tuple(events), lines

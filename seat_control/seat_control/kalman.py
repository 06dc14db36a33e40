"""The estimator objects of a control loop (no rclpy): the steady-state Kalman filter with its
feedback law, and the matcher that assembles its measurement vector from several topics.

:class:`SteadyStateKalman` holds a :class:`~seat_control.estimation.KalmanDesign`'s arrays,
the gain on the estimate, the stroke guard and the filter's state, and steps them with the one
compiled kernel, :func:`~seat_control.estimation.kf_step`::

    x_filt = x_pred + M (y - C x_pred)                         # update(y)
    u      = guard(sat(-K (x_filt - level)))                   # the full-state law's guard
    x_pred = A x_filt + B u                                    # predict(u)

where ``level`` is the road-level reference of the law (:mod:`seat_control.level`; off for
the paper's law) tracked on the estimate.

The controller node calls :meth:`SteadyStateKalman.step` once per state; the offline closed
loop (:func:`seat_control.closed_loop_est.simulate_estimated`) passes the same object's
:meth:`SteadyStateKalman.kernel_args` into its compiled loop, which calls the same kernel. So
the filter and its guard exist once.

:class:`MeasurementMatcher` combines samples that carry the same stamp (seat accelerometer,
stroke, floor accelerometer, force: one slot each, in ``SensorSpec.sensors`` order) into one
measurement vector y.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import EstimatorError
from .estimation import (KalmanDesign, gain_on_estimate, kf_predict, kf_step, kf_step_level,
                         kf_update)
from .feedback import level_feedback
from .level import OFF, LevelReference, level_relative, level_state

__all__ = ["SteadyStateKalman", "MeasurementMatcher"]


def _guard_value(name: str, v, hi: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
            or not math.isfinite(float(v)) or float(v) < 0.0 or (hi is not None and v > hi):
        rng = ">= 0" if hi is None else f"in [0, {hi:g}]"
        raise EstimatorError(f"{name} must be a finite number {rng}, got {v!r}")
    return float(v)


class SteadyStateKalman:
    """A steady-state Kalman filter with a saturated, stroke-guarded feedback on its estimate.

    Parameters
    ----------
    design : KalmanDesign
        The filter (:func:`seat_control.estimation.design_kalman`); its ``A``, ``B``, ``C``
        and ``M`` are copied (float64, C-contiguous).
    K : StateFeedback, LQGDesign or array_like, optional
        Gain on the estimate, as :func:`~seat_control.estimation.gain_on_estimate` takes it
        ((7,) on the plant state, (9,) or (n,) on the estimate). Default zeros: estimate
        only, u = 0.
    stroke_limit_m, stroke_taper : float, keyword
        The stroke guard of the full-state law
        (:func:`seat_control.controllers.stroke_guard`) on the estimated stroke
        x_filt[0] - x_filt[2] [m]; ``stroke_limit_m`` 0 = off. Settable attributes (checked,
        stored as float): a change takes effect at the next :meth:`step`.
    x_hat0 : (n,) array_like, keyword
        Prior estimate x_hat[0|-1]; default ``design.initial_estimate()`` (at rest, level 0).
    level : LevelReference, keyword
        The road-level reference of the law on the estimate (default: the level of ``K`` if
        it is a law with one, else off); :meth:`set_level` changes it.

    Attributes
    ----------
    A, B, C, M : ndarray
        The design's arrays (do not rebind; :meth:`kernel_args` hands them to compiled loops).
    x_pred : (n,) ndarray
        A-priori estimate x_hat[k|k-1] (after :meth:`step` or :meth:`predict`: x_hat[k+1|k]).
    x_filt : (n,) ndarray
        A-posteriori estimate x_hat[k|k] of the last :meth:`update` or :meth:`step`.
        Both are updated in place, never rebound.

    Notes
    -----
    Nothing is allocated per step: :meth:`step`, :meth:`update` and :meth:`predict` run the
    compiled kernels on the preallocated arrays. ``y`` must be a float64 (m,) array (the
    caller's preallocated buffer, e.g. filled by :meth:`MeasurementMatcher.take`).
    :meth:`set_gain` builds the new gain off the loop and swaps it in with one reference
    assignment, so a loop thread sees either the old or the new gain, whole.
    """

    def __init__(self, design: KalmanDesign, K=None, *, stroke_limit_m: float = 0.05,
                 stroke_taper: float = 0.8, x_hat0=None,
                 level: LevelReference | None = None) -> None:
        if not isinstance(design, KalmanDesign):
            raise EstimatorError(f"design must be a KalmanDesign, got {type(design).__name__}")
        self.design = design
        self.A = np.array(design.A, dtype=float, order="C")
        self.B = np.array(design.B, dtype=float, order="C").reshape(-1)
        self.C = np.array(design.C, dtype=float, order="C")
        self.M = np.array(design.M, dtype=float, order="C")
        n = self.A.shape[0]
        self._K = np.zeros(n)
        if K is not None:
            self.set_gain(K)
        self.stroke_limit_m = stroke_limit_m
        self.stroke_taper = stroke_taper
        self.x_pred = np.zeros(n)
        self.x_filt = np.zeros(n)
        self._xc = np.zeros(n)
        self.set_level(getattr(K, "level", OFF) if level is None else level)
        self.reset(x_hat0)

    # ------------------------------------------------------------------ sizes and gain
    @property
    def n_states(self) -> int:
        """Estimator states n (the design's)."""
        return self.design.n_states

    @property
    def n_outputs(self) -> int:
        """Measurements m, the length of y (the design's)."""
        return self.design.n_outputs

    @property
    def stroke_limit_m(self) -> float:
        """End stop of the stroke guard |z1 - z2| [m] (0 = off)."""
        return self._limit

    @stroke_limit_m.setter
    def stroke_limit_m(self, v: float) -> None:
        self._limit = _guard_value("stroke_limit_m", v)   # a float always: one kernel type

    @property
    def stroke_taper(self) -> float:
        """Fraction of the stroke limit where the guard starts [-]."""
        return self._taper

    @stroke_taper.setter
    def stroke_taper(self, v: float) -> None:
        self._taper = _guard_value("stroke_taper", v, 1.0)

    @property
    def K(self) -> np.ndarray:
        """(n,) gain on the estimate in use (replace it with :meth:`set_gain`, do not write
        into it: a compiled loop may be reading it)."""
        return self._K

    def set_gain(self, K) -> None:
        """Use gain ``K`` (any form :func:`~seat_control.estimation.gain_on_estimate` takes)
        from the next step on. The gain is copied, validated and swapped in atomically.

        Raises
        ------
        EstimatorError
            Wrong number of values or non-finite gain (the old gain stays).
        """
        self._K = np.array(gain_on_estimate(K, self.A.shape[0]), dtype=float, order="C")

    def set_level(self, level: LevelReference) -> None:
        """Use the road-level reference ``level`` from the next step on; the level tracked so
        far carries over if both the old and the new reference are on."""
        if not isinstance(level, LevelReference):
            raise EstimatorError(f"level must be a LevelReference, got {type(level).__name__}")
        Af, Bf = level.matrices()
        s = level_state(level)
        old = getattr(self, "level", None)
        if old is not None and old.active and level.active:
            s[:] = self.level_s
        self.level_Af, self.level_Bf, self.level_s = Af, Bf, s
        self.level = level

    def reset(self, x_hat0=None) -> None:
        """Restart from the prior ``x_hat0`` (default ``design.initial_estimate()``), in
        place; x_filt is set to the same prior; the level reference restarts."""
        x0 = (self.design.initial_estimate() if x_hat0 is None
              else np.asarray(x_hat0, dtype=float))
        if x0.shape != (self.n_states,) or not np.all(np.isfinite(x0)):
            raise EstimatorError(f"x_hat0 must be {self.n_states} finite values, got shape "
                                 f"{x0.shape}")
        self.x_pred[:] = x0
        self.x_filt[:] = x0
        self.level_s[:] = level_state(self.level)

    # ------------------------------------------------------------------ the filter
    def update(self, y: np.ndarray) -> np.ndarray:
        """Measurement update ``x_filt = x_pred + M (y - C x_pred)``; returns ``x_filt``.
        y : (m,) float64 in the order and SI units of ``design.sensors``."""
        kf_update(self.C, self.M, self.x_pred, y, self.x_filt)
        return self.x_filt

    def predict(self, u: float) -> None:
        """Time update from the last update's estimate, ``x_pred = A x_filt + B u``, with the
        command ``u`` the plant actually held [-]."""
        kf_predict(self.A, self.B, self.x_filt, u, self.x_pred)

    def step(self, y: np.ndarray) -> float:
        """One control tick: update with ``y``, ``u = guard(sat(-K (x_filt - level)))``,
        predict with ``u``. Returns u in [-1, 1] (a NaN estimate gives 0, fail-passive)."""
        return kf_step_level(self.A, self.B, self.C, self.M, self._K, self.level_Af,
                             self.level_Bf, self.level_s, self._xc, self.x_pred, y,
                             self.x_filt, self._limit, self._taper)

    def command(self) -> float:
        """The law on the current ``x_filt`` relative to the road level, stepping the level
        reference: :meth:`update`, :meth:`command`, :meth:`predict` is :meth:`step`."""
        return float(level_feedback(self._K, self.level_Af, self.level_Bf, self.level_s,
                                    self.x_filt, self._xc, self._limit, self._taper))

    def skip(self, y: np.ndarray, u_held: float) -> None:
        """A tick whose command is not sent (the loop fell behind): update with ``y``, step
        the level reference on the estimate, predict with the command the plant held."""
        kf_update(self.C, self.M, self.x_pred, y, self.x_filt)
        level_relative(self.level_Af, self.level_Bf, self.level_s, self.x_filt, self._xc)
        kf_predict(self.A, self.B, self.x_filt, u_held, self.x_pred)

    def kernel_args(self) -> tuple:
        """``(A, B, C, M, K, Af, Bf, s, xc, x_pred, x_filt, stroke_limit_m, stroke_taper)``:
        what a compiled loop passes to :func:`~seat_control.estimation.kf_step_level` (with
        its ``y`` between ``x_pred`` and ``x_filt``) to step this filter in place, as
        :meth:`step` does."""
        return (self.A, self.B, self.C, self.M, self._K, self.level_Af, self.level_Bf,
                self.level_s, self._xc, self.x_pred, self.x_filt, self._limit, self._taper)

    def warm_up(self) -> None:
        """Compile (or load from the cache) the kernels for these arrays, on scratch copies
        of the state: call before entering a real-time loop."""
        xp, xf, y = self.x_pred.copy(), self.x_filt.copy(), np.zeros(self.n_outputs)
        kf_step(self.A, self.B, self.C, self.M, self._K, xp, y, xf, self._limit, self._taper)
        kf_step_level(self.A, self.B, self.C, self.M, self._K, self.level_Af, self.level_Bf,
                      self.level_s.copy(), self._xc.copy(), xp, y, xf, self._limit,
                      self._taper)
        kf_update(self.C, self.M, xp, y, xf)
        kf_predict(self.A, self.B, xf, 0.0, xp)
        level_feedback(self._K, self.level_Af, self.level_Bf, self.level_s.copy(), xf,
                       self._xc.copy(), self._limit, self._taper)   # not the live level


class MeasurementMatcher:
    """Assemble measurement vectors from samples that arrive one value at a time.

    Each source (a topic, or a field of one) feeds one slot of y; samples of the same
    measurement carry the same stamp. :meth:`put` files a sample under its stamp and tells
    when that stamp's set is complete; :meth:`pop` hands out the oldest complete set,
    :meth:`take` the set of a given stamp (a loop driven by one of the topics). Once a stamp
    is handed out, every older set is stale: it is dropped, and samples that arrive later
    for it or an older stamp are refused (but still count as the slot's newest value).

    Parameters
    ----------
    n_slots : int
        Length m of y (> 0).
    depth : int
        Stamps kept pending (> 0); a new stamp beyond that drops the oldest pending set.

    Attributes
    ----------
    latest : list of float
        Newest finite value of each slot in order of arrival (NaN before the first).
    complete, held, dropped, late : int
        Sets handed out complete; slots :meth:`take` filled from ``latest``; pending sets
        dropped unused (stale or evicted); samples refused as older than a set handed out.
    """

    def __init__(self, n_slots: int, depth: int = 64) -> None:
        for name, v in (("n_slots", n_slots), ("depth", depth)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise EstimatorError(f"{name} must be an integer > 0, got {v!r}")
        self.n_slots, self.depth = int(n_slots), int(depth)
        # plain lists, preallocated: cheaper per sample than numpy element access
        self._values = [[math.nan] * self.n_slots for _ in range(self.depth)]
        self._mask = [0] * self.depth
        self._rows: dict[int, int] = {}             # stamp -> row, in order of first sample
        self._free = list(range(self.depth - 1, -1, -1))
        self._full = (1 << self.n_slots) - 1
        self._done_ns = -(1 << 63)                  # newest stamp handed out
        self.latest = [math.nan] * self.n_slots
        self.complete = self.held = self.dropped = self.late = 0

    def put(self, slot: int, stamp_ns: int, value: float) -> bool:
        """File ``value`` for ``slot`` under ``stamp_ns`` [ns]; True when that stamp's set is
        now complete. A non-finite value is ignored (False); a repeated one replaces the
        earlier value of the slot."""
        if not math.isfinite(value):
            return False
        if not 0 <= slot < self.n_slots:
            raise EstimatorError(f"slot must be in [0, {self.n_slots}), got {slot!r}")
        self.latest[slot] = value
        if stamp_ns <= self._done_ns:
            self.late += 1
            return False
        rows = self._rows
        row = rows.get(stamp_ns)
        if row is None:
            if not self._free:                      # evict the oldest pending set
                self._free.append(rows.pop(next(iter(rows))))
                self.dropped += 1
            row = self._free.pop()
            rows[stamp_ns] = row
            self._mask[row] = 0
        self._values[row][slot] = value
        mask = self._mask[row] | (1 << slot)
        self._mask[row] = mask
        return mask == self._full

    def pending(self) -> int:
        """Number of stamps with samples not handed out yet."""
        return len(self._rows)

    def pop(self, out: np.ndarray) -> int | None:
        """Write the oldest complete set into ``out`` (m,) and return its stamp [ns], dropping
        the (partial) sets older than it; None (``out`` untouched) when no set is complete."""
        best = None
        for s, r in self._rows.items():
            if self._mask[r] == self._full and (best is None or s < best):
                best = s
        if best is None:
            return None
        vals = self._values[self._rows[best]]
        for i in range(self.n_slots):
            out[i] = vals[i]
        self._hand_out(best)
        self.complete += 1
        return best

    def take(self, stamp_ns: int, out: np.ndarray) -> int:
        """Write the set of ``stamp_ns`` into ``out`` (m,), a slot it lacks from ``latest``;
        the set and every older one are then done. Returns how many slots came from
        ``latest`` (0: a complete match), or -1 if a lacking slot never had a value (``out``
        then holds NaN there and is no measurement)."""
        row = self._rows.get(stamp_ns)
        latest = self.latest
        if row is None:
            mask, vals = 0, latest
        else:
            mask, vals = self._mask[row], self._values[row]
        held, never = 0, False
        for i in range(self.n_slots):
            if mask >> i & 1:
                out[i] = vals[i]
            else:
                v = latest[i]
                out[i] = v
                held += 1
                never = never or v != v
        self._hand_out(stamp_ns)
        if never:
            return -1
        if held:
            self.held += held
        else:
            self.complete += 1
        return held

    def _hand_out(self, stamp_ns: int) -> None:
        if stamp_ns > self._done_ns:
            self._done_ns = stamp_ns
        rows = self._rows
        row = rows.pop(stamp_ns, None)
        if row is not None:
            self._free.append(row)
        if rows:                                    # the older sets are stale now
            for s in [s for s in rows if s < stamp_ns]:
                self._free.append(rows.pop(s))
                self.dropped += 1


"""Discrete road events on top of a road: speed humps, potholes, steps, and the terrain of
:mod:`.terrain` (grades and hills) (no ROS).

Every event starts at a distance ``at_m`` [m] along the road and adds an elevation [m]
(positive up) to the road it is placed on; events superpose by plain addition. With ``s =
x - at_m`` the distance past the event's start:

* :class:`SpeedHump` of height h and total length L along the road:

  - ``"circular"`` (round-top): the circular arc through both ends and the crown,
    radius ``R = (L^2/4 + h^2) / (2 h)``, ``z = sqrt(R^2 - (s - L/2)^2) - (R - h)``
    (evaluated as ``h - u^2 / (R + sqrt(R^2 - u^2))``, ``u = s - L/2``, without the
    cancellation); needs ``h <= L/2`` (otherwise the arc is no function of s);
  - ``"flat-top"``: a plateau of length p at height h between two linear ramps of length
    ``(L - p) / 2`` each (gradient ``2 h / (L - p)``); needs ``0 < p < L``;
  - ``"sinusoidal"``: the raised cosine ``z = h/2 (1 - cos(2 pi s / L)) = h sin^2(pi s/L)``
    over the whole length (zero slope at both ends and at the crown).

* :class:`Pothole` of depth d and length L: the cosine dip ``z = -d/2 (1 - cos(2 pi s/L))``,
  so the surface goes down by d at the middle and meets the road with zero slope at both
  ends (a model of ours: potholes have no standard shape).
* :class:`Step` of signed height h: the road level changes for good, by h, at ``at_m``. With
  ``ramp_m = 0`` (the default) it is an ideal step, a discontinuity: ``z = h`` for
  ``x >= at_m`` and 0 before, so at 1 kHz sampling the tyre sees a jump within one sample.
  With ``ramp_m > 0`` the level changes linearly over that distance instead.

Humps and potholes are zero outside the open interval ``0 < s < L`` (exactly zero at their
ends). Each distance is evaluated on its own with elementwise numpy operations, so a chunk
of distances gives bit for bit what the whole array gives.

Sources and typical dimensions (hedged: we have read the public summaries quoted here, not
every table of the documents). In Great Britain the Highways (Road Humps) Regulations 1999
(SI 1999/1025) require a road hump to be 25 to 100 mm high and at least 900 mm long, with no
vertical face over 6 mm; they prescribe no exact profile. The TRL's early track trials led to
the "standard" 3.7 m long circular-profile (round-top) hump, up to 100 mm high (TRL Report
377, which also reviews sinusoidal humps and flat-top humps with sinusoidal ramps). TRL
Report 186 studied 75 mm high humps with ramp gradients of 1:10 to 1:15. The DfT's Local
Transport Note 1/07 "Traffic Calming" (2007) is the current design guidance for round-top,
flat-top and sinusoidal humps. So ``hump:circular:h=0.075,l=3.7`` is a typical round-top
hump, and ``hump:flat-top:h=0.075,l=6,p=2.5`` a flat-top one with 1:23 ramps (typical
ramps are steeper, 1:10 to 1:15: ``l=4.5,p=2.5`` gives 1:13). Built sinusoidal humps follow
tabulated offsets, sometimes with a level top; the raised cosine here is a model of that
shape that we have not checked against those tables.

The tyre is a point contact in this stack's plant (eq. 26 of the paper): it follows the
profile exactly. A real tyre envelops an obstacle shorter than its contact patch (a few
decimetres for a bus tyre), so a short pothole or an ideal step excites the plant harder here
than on a bus; no enveloping filter is applied.

Text specs (the CLI's ``--road-event``, the road node's ``road_events``, ``# event:`` lines
of a road CSV), one event each::

    hump:PROFILE:h=H,l=L[,p=P]@AT      hump:circular:h=0.075,l=3.7@100
                                       hump:flat-top:h=0.075,l=6,p=2.5@150
                                       hump:sinusoidal:h=0.1,l=3.7@200
    pothole:d=D,l=L@AT                 pothole:d=0.05,l=0.6@120
    step:h=H[,r=R]@AT                  step:h=0.03@300    step:h=-0.02,r=0.1@400
    grade:pct=P[,len=L][,r=R]@AT       grade:pct=6@200,len=300  (keys may follow AT)
    hill:h=H,l=L@AT                    hill:h=12,l=600@100

All numbers in metres (``float`` syntax) but ``pct`` (grade, %): ``h`` height
(``height_m``; signed for a step and a hill), ``l`` and ``len`` length (``length_m``), ``p``
plateau (``plateau_m``, flat-top humps only, required there), ``d`` depth (``depth_m``, > 0:
the surface goes down), ``r`` ramp (``ramp_m``: a step's, default 0; a grade's vertical
curves, default 50) and ``AT`` the start distance (``at_m``). Keys may come in any order,
before ``@AT`` or after it (``@AT,KEY=VALUE``); blanks around tokens are ignored; the kind
and the profile are case-insensitive.
Several specs join with ``;`` (:func:`parse_events`). :func:`format_event` writes the same
spec back, with every number as ``repr`` writes it, so ``parse_event(format_event(e)) == e``.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Union

import numpy as np

from .checks import MAX_EVENT_HEIGHT_M
from .checks import height as _height
from .checks import length as _length
from .checks import number as _number
from .checks import set_fields as _set
from .errors import RoadError
from .terrain import Grade, Hill, raised_cosine

__all__ = ["SpeedHump", "Pothole", "Step", "Grade", "Hill", "RoadEvent", "HUMP_PROFILES", "EVENT_KINDS",
           "MAX_EVENT_HEIGHT_M", "event_elevation", "parse_event", "parse_events",
           "format_event", "format_events"]

#: Accepted ``SpeedHump.profile`` values.
HUMP_PROFILES: tuple[str, ...] = ("circular", "flat-top", "sinusoidal")
#: Kinds of the text spec.
EVENT_KINDS: tuple[str, ...] = ("hump", "pothole", "step", "grade", "hill")



# ----------------------------------------------------------------------------- events
@dataclass(frozen=True, kw_only=True)
class SpeedHump:
    """A speed hump (road hump) on the road, positive up (shapes in the module notes).

    Parameters
    ----------
    at_m : float
        Distance along the road where the hump starts [m], finite.
    profile : {"circular", "flat-top", "sinusoidal"}
        Shape of the hump (case-insensitive).
    height_m : float
        Height h of the crown or plateau above the road [m], 0 < h <= 1 (typical: 0.025 to
        0.1); for ``"circular"`` also h <= length_m / 2.
    length_m : float
        Total length L along the road [m], > 0 (typical round-top: 3.7).
    plateau_m : float, optional
        ``"flat-top"`` only (required there): plateau length p [m], 0 < p < L; the two
        ramps share the rest equally. Must be 0 (the default) for the other profiles.

    Raises
    ------
    RoadError
        One line naming the bad field and its value.
    """

    at_m: float
    profile: str
    height_m: float
    length_m: float
    plateau_m: float = 0.0

    def __post_init__(self) -> None:
        c = "SpeedHump"
        prof = self.profile.strip().lower() if isinstance(self.profile, str) else self.profile
        if prof not in HUMP_PROFILES:
            raise RoadError(f"SpeedHump.profile must be one of {', '.join(HUMP_PROFILES)}, "
                            f"got {self.profile!r}")
        at = _number(c, "at_m", self.at_m)
        h = _height(c, "height_m", self.height_m)
        length = _length(c, "length_m", self.length_m)
        p = _number(c, "plateau_m", self.plateau_m)
        if prof == "flat-top":
            if not 0.0 < p < length:
                raise RoadError(f"SpeedHump.plateau_m must be > 0 m and < length_m = "
                                f"{length!r} m for profile 'flat-top', got {self.plateau_m!r}")
        elif p != 0.0:
            raise RoadError(f"SpeedHump.plateau_m applies only to profile 'flat-top', got "
                            f"{self.plateau_m!r} for profile {prof!r}")
        if prof == "circular" and h > length / 2.0:
            raise RoadError(f"SpeedHump.height_m must be <= length_m / 2 = {length / 2.0!r} m "
                            f"for profile 'circular' (a circular arc through the ends and "
                            f"the crown), got {self.height_m!r}")
        _set(self, profile=prof, at_m=at, height_m=h, length_m=length, plateau_m=p)

    @property
    def end_m(self) -> float:
        """Distance where the hump ends, ``at_m + length_m`` [m]."""
        return self.at_m + self.length_m

    @property
    def radius_m(self) -> float:
        """Radius of the arc of a ``"circular"`` hump, ``(L^2/4 + h^2) / (2 h)`` [m]
        (``math.nan`` for the other profiles)."""
        if self.profile != "circular":
            return math.nan
        h, length = self.height_m, self.length_m
        return (length * length / 4.0 + h * h) / (2.0 * h)

    @property
    def ramp_m(self) -> float:
        """Length of each ramp of a ``"flat-top"`` hump, ``(L - p) / 2`` [m] (``math.nan``
        for the other profiles)."""
        if self.profile != "flat-top":
            return math.nan
        return (self.length_m - self.plateau_m) / 2.0

    def elevation_m(self, x_m: np.ndarray | float) -> np.ndarray:
        """Elevation added by this hump at distances ``x_m`` [m] (same shape, float64)."""
        x = np.asarray(x_m, dtype=np.float64)
        out = np.zeros(x.shape)
        s = x - self.at_m
        inside = (s > 0.0) & (s < self.length_m)
        si = s[inside]
        h, length = self.height_m, self.length_m
        if self.profile == "circular":
            r = self.radius_m
            u2 = (si - length / 2.0) ** 2
            z = h - u2 / (r + np.sqrt(np.maximum(r * r - u2, 0.0)))
            out[inside] = np.maximum(z, 0.0)
        elif self.profile == "flat-top":
            ramp = self.ramp_m
            out[inside] = h * np.minimum(np.minimum(si / ramp, (length - si) / ramp), 1.0)
        else:
            out[inside] = h * raised_cosine(si, length)
        return out


@dataclass(frozen=True, kw_only=True)
class Pothole:
    """A pothole: a cosine dip of depth ``depth_m`` over ``length_m`` (module notes).

    Parameters
    ----------
    at_m : float
        Distance along the road where the pothole starts [m], finite.
    depth_m : float
        Depth d [m], 0 < d <= 1: the surface goes *down* by d at the middle.
    length_m : float
        Length L along the road [m], > 0.

    Raises
    ------
    RoadError
        One line naming the bad field and its value.
    """

    at_m: float
    depth_m: float
    length_m: float

    def __post_init__(self) -> None:
        c = "Pothole"
        _set(self, at_m=_number(c, "at_m", self.at_m),
             depth_m=_height(c, "depth_m", self.depth_m),
             length_m=_length(c, "length_m", self.length_m))

    @property
    def end_m(self) -> float:
        """Distance where the pothole ends, ``at_m + length_m`` [m]."""
        return self.at_m + self.length_m

    def elevation_m(self, x_m: np.ndarray | float) -> np.ndarray:
        """Elevation added by this pothole at distances ``x_m`` [m] (<= 0; same shape)."""
        x = np.asarray(x_m, dtype=np.float64)
        out = np.zeros(x.shape)
        s = x - self.at_m
        inside = (s > 0.0) & (s < self.length_m)
        out[inside] = -self.depth_m * raised_cosine(s[inside], self.length_m)
        return out


@dataclass(frozen=True, kw_only=True)
class Step:
    """A step that stays: the road level changes by ``height_m`` for good at ``at_m``.

    Parameters
    ----------
    at_m : float
        Distance of the step [m], finite.
    height_m : float
        Change of level [m], signed (> 0 up, < 0 down), nonzero, ``|h| <= 1``.
    ramp_m : float, optional
        Length over which the level changes linearly [m], >= 0. Default 0: an ideal step,
        a discontinuity (``h`` from ``x >= at_m`` on; the tyre sees a one-sample jump).

    Raises
    ------
    RoadError
        One line naming the bad field and its value.
    """

    at_m: float
    height_m: float
    ramp_m: float = 0.0

    def __post_init__(self) -> None:
        c = "Step"
        ramp = _number(c, "ramp_m", self.ramp_m)
        if ramp < 0.0:
            raise RoadError(f"Step.ramp_m must be a finite number >= 0 m, got {self.ramp_m!r}")
        _set(self, at_m=_number(c, "at_m", self.at_m),
             height_m=_height(c, "height_m", self.height_m, signed=True), ramp_m=ramp)

    @property
    def end_m(self) -> float:
        """Distance from which the new level holds, ``at_m + ramp_m`` [m]."""
        return self.at_m + self.ramp_m

    def elevation_m(self, x_m: np.ndarray | float) -> np.ndarray:
        """Elevation added by this step at distances ``x_m`` [m] (same shape, float64)."""
        x = np.asarray(x_m, dtype=np.float64)
        s = x - self.at_m
        if self.ramp_m == 0.0:
            return np.where(s >= 0.0, self.height_m, 0.0)
        return self.height_m * np.clip(s / self.ramp_m, 0.0, 1.0)


#: Any road event.
RoadEvent = Union[SpeedHump, Pothole, Step, Grade, Hill]
_EVENT_TYPES = (SpeedHump, Pothole, Step, Grade, Hill)
_TYPE_NAMES = "SpeedHump, Pothole, Step, Grade or Hill"


def event_elevation(events: Iterable[RoadEvent], x_m: np.ndarray | float) -> np.ndarray:
    """Sum of the elevations of ``events`` at distances ``x_m``.

    Parameters
    ----------
    events : iterable of SpeedHump, Pothole, Step, Grade or Hill
        The events, summed in the order given (none: zeros).
    x_m : array_like, any shape
        Distances along the road [m], finite.

    Returns
    -------
    ndarray, same shape as ``x_m``
        Elevation [m] (float64), positive up. Each distance is evaluated on its own, so a
        chunk of distances gives bit for bit what the whole array gives.

    Raises
    ------
    RoadError
        If a distance is not finite, or an item is not a road event.
    """
    x = np.asarray(x_m, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        raise RoadError("x_m must be finite distances in m (got NaN or Inf)")
    out = np.zeros(x.shape)
    for ev in events:
        if not isinstance(ev, _EVENT_TYPES):
            raise RoadError(f"road events must be {_TYPE_NAMES}, got {type(ev).__name__}")
        out += ev.elevation_m(x)
    return out


# ------------------------------------------------------------------------- text specs
#: kind -> {key: (field, required)}
_KEYS: dict[str, dict[str, tuple[str, bool]]] = {
    "hump": {"h": ("height_m", True), "l": ("length_m", True), "p": ("plateau_m", False)},
    "pothole": {"d": ("depth_m", True), "l": ("length_m", True)},
    "step": {"h": ("height_m", True), "r": ("ramp_m", False)},
    "grade": {"pct": ("percent", True), "len": ("length_m", False), "r": ("ramp_m", False)},
    "hill": {"h": ("height_m", True), "l": ("length_m", True)},
}
_EXAMPLE = {"hump": "hump:circular:h=0.075,l=3.7@100", "pothole": "pothole:d=0.05,l=0.6@120",
            "step": "step:h=0.03@300", "grade": "grade:pct=6@200,len=300",
            "hill": "hill:h=12,l=600@100"}
_CLASSES = {"pothole": Pothole, "step": Step, "grade": Grade, "hill": Hill}


def _keys_text(kind: str) -> str:
    return ", ".join(f"{k} ({f})" for k, (f, _) in _KEYS[kind].items())


def parse_event(spec: str) -> RoadEvent:
    """One event from its text spec (grammar in the module notes).

    Parameters
    ----------
    spec : str
        E.g. ``"hump:circular:h=0.075,l=3.7@100"``, ``"pothole:d=0.05,l=0.6@120"``,
        ``"step:h=0.03@300"``.

    Returns
    -------
    SpeedHump, Pothole, Step, Grade or Hill

    Raises
    ------
    RoadError
        One line, ``road event '<spec>': <problem>``, naming the bad token or field.
    """
    if not isinstance(spec, str):
        raise RoadError(f"a road event spec must be a string, got {type(spec).__name__}")
    text = spec.strip()

    def fail(problem: str) -> RoadError:
        return RoadError(f"road event {text!r}: {problem}")

    body, sep, at_text = text.rpartition("@")
    if not sep:
        example = _EXAMPLE.get(text.split(":")[0].strip().lower(), _EXAMPLE["hump"])
        raise fail(f"missing '@AT' (the start distance in m), e.g. {example}")
    # keys may also follow the distance: grade:pct=6@200,len=300
    at_text, *after = at_text.split(",")
    try:
        at = float(at_text)
    except ValueError:
        raise fail(f"start distance {at_text.strip()!r} after '@' is not a number "
                   "(m)") from None
    parts = [p.strip() for p in body.split(":")]
    if after:
        parts[-1] = ",".join([parts[-1], *after])
    kind = parts[0].lower()
    if kind not in _KEYS:
        raise fail(f"unknown kind {parts[0]!r} (kinds: {', '.join(EVENT_KINDS)})")
    profile = None
    if kind == "hump":
        if len(parts) != 3:
            raise fail(f"a hump is hump:PROFILE:KEY=VALUE,...@AT with PROFILE one of "
                       f"{', '.join(HUMP_PROFILES)}, e.g. {_EXAMPLE['hump']}")
        profile = parts[1].lower()
        if profile not in HUMP_PROFILES:
            raise fail(f"unknown hump profile {parts[1]!r} (profiles: "
                       f"{', '.join(HUMP_PROFILES)})")
    elif len(parts) != 2:
        raise fail(f"a {kind} is {kind}:KEY=VALUE,...@AT, e.g. {_EXAMPLE[kind]}")
    keys = _KEYS[kind]
    values: dict[str, float] = {}
    for token in (t.strip() for t in parts[-1].split(",")):
        key, eq, value = (s.strip() for s in token.partition("="))
        if not eq or not key:
            raise fail(f"bad token {token!r} (expected KEY=VALUE with KEY one of "
                       f"{_keys_text(kind)})")
        key = key.lower()
        if key not in keys:
            raise fail(f"unknown key {key!r} for a {kind} (keys: {_keys_text(kind)})")
        field = keys[key][0]
        if field in values:
            raise fail(f"key {key!r} given twice")
        try:
            values[field] = float(value)
        except ValueError:
            raise fail(f"{key}={value!r} is not a number ({field})") from None
    for key, (field, required) in keys.items():
        if required and field not in values:
            raise fail(f"missing {key}= ({field})")
    if profile == "flat-top" and "plateau_m" not in values:
        raise fail("missing p= (plateau_m) of a flat-top hump")
    try:
        if kind == "hump":
            return SpeedHump(at_m=at, profile=profile, **values)  # type: ignore[arg-type]
        return _CLASSES[kind](at_m=at, **values)
    except RoadError as exc:
        raise fail(str(exc)) from None


def parse_events(specs: str | RoadEvent | Iterable[str | RoadEvent] | None
                 ) -> tuple[RoadEvent, ...]:
    """Events from specs, in order: one string of specs joined with ``;``, an iterable of
    such strings and/or event objects, or None/empty (no events).

    Returns
    -------
    tuple of SpeedHump, Pothole, Step, Grade or Hill

    Raises
    ------
    RoadError
        One line naming the bad spec (see :func:`parse_event`), or a bad item's type.
    """
    if specs is None:
        return ()
    if isinstance(specs, (str, *_EVENT_TYPES)):
        specs = (specs,)
    try:
        items = list(specs)  # type: ignore[arg-type]
    except TypeError:
        raise RoadError(f"road events must be specs or {_TYPE_NAMES} objects, got "
                        f"{type(specs).__name__}") from None
    out: list[RoadEvent] = []
    for item in items:
        if isinstance(item, _EVENT_TYPES):
            out.append(item)
        elif isinstance(item, str):
            out.extend(parse_event(s) for s in item.split(";") if s.strip())
        else:
            raise RoadError(f"road events must be specs or {_TYPE_NAMES} objects, got "
                            f"{type(item).__name__}")
    return tuple(out)


def _num(v: float) -> str:
    r = repr(float(v))
    return r[:-2] if r.endswith(".0") else r


def format_event(ev: RoadEvent) -> str:
    """The text spec of ``ev`` (``parse_event(format_event(ev)) == ev``).

    Raises
    ------
    RoadError
        If ``ev`` is not a road event.
    """
    if isinstance(ev, SpeedHump):
        plateau = f",p={_num(ev.plateau_m)}" if ev.profile == "flat-top" else ""
        return (f"hump:{ev.profile}:h={_num(ev.height_m)},l={_num(ev.length_m)}{plateau}"
                f"@{_num(ev.at_m)}")
    if isinstance(ev, Pothole):
        return f"pothole:d={_num(ev.depth_m)},l={_num(ev.length_m)}@{_num(ev.at_m)}"
    if isinstance(ev, Step):
        ramp = f",r={_num(ev.ramp_m)}" if ev.ramp_m else ""
        return f"step:h={_num(ev.height_m)}{ramp}@{_num(ev.at_m)}"
    if isinstance(ev, Grade):
        return (f"grade:pct={_num(ev.percent)},len={_num(ev.length_m)},r={_num(ev.ramp_m)}"
                f"@{_num(ev.at_m)}")
    if isinstance(ev, Hill):
        return f"hill:h={_num(ev.height_m)},l={_num(ev.length_m)}@{_num(ev.at_m)}"
    raise RoadError(f"not a road event: {type(ev).__name__}")


def format_events(events: Iterable[RoadEvent]) -> str:
    """The specs of ``events`` joined with ``"; "`` (what :func:`parse_events` reads)."""
    return "; ".join(format_event(e) for e in events)

"""ISO 8608 displacement PSD of road roughness, eq. (23) of the paper, and the road classes.

The one-sided spatial PSD of the road elevation is

    Phi(n) = Phi(n0) * (n / n0) ** -w            [m^2/(cycles/m) = m^3]

with the reference spatial frequency ``n0 = 0.1`` cycles/m and the waviness ``w = 2``.

Road classes
------------
Two families of names are accepted, case-insensitively (surrounding blanks are ignored):

``"A"``, ``"B"``, ``"C"``, ``"D"``
    The paper's Table 3 (the project's default): Phi(n0) = 8, 16, 128 and 512 x 1e-6 m^3.
``"ISO-A"`` ... ``"ISO-H"``
    ISO 8608's classes at the geometric mean of each class band: Phi(n0) = 16, 64, 256, 1024,
    4096, 16384, 65536 and 262144 x 1e-6 m^3 (each class is 4x the previous one; its band
    runs from half to twice its geometric mean, e.g. ISO B is 32e-6 to 128e-6 m^3).

The paper's names do NOT coincide with the standard's: the paper's "A" (8e-6) and "B" (16e-6)
both lie inside ISO class A, its "C" (128e-6) sits on the ISO B/C boundary and its "D"
(512e-6) on the ISO C/D boundary. See ``docs/road.md``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from .errors import RoadError

__all__ = [
    "N0_CYCLES_M",
    "WAVINESS",
    "RoadClass",
    "PAPER_CLASSES",
    "ISO_CLASSES",
    "ROAD_CLASSES",
    "road_class",
    "road_class_names",
    "psd_m3",
]

#: Reference spatial frequency n0 of eq. (23) and ISO 8608 [cycles/m].
N0_CYCLES_M: float = 0.1
#: Standard waviness w of eq. (23) and ISO 8608 [-].
WAVINESS: float = 2.0


def _is_real(v: object) -> bool:
    if isinstance(v, bool):
        return False
    try:
        return math.isfinite(float(v))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class RoadClass:
    """One road roughness class: the parameters of eq. (23).

    Parameters
    ----------
    name : str
        Class name, e.g. ``"B"`` or ``"ISO-C"``.
    phi_n0_m3 : float
        Unevenness index Phi(n0) [m^2/(cycles/m) = m^3], finite and > 0.
    n0_cycles_m : float, optional
        Reference spatial frequency n0 [cycles/m], finite and > 0. Default 0.1.
    waviness : float, optional
        Waviness w [-], finite and > 0. Default 2.
    source : str, optional
        Where the value comes from (shown by :meth:`describe`).

    Raises
    ------
    RoadError
        If a field is not a finite positive number or the name is empty.
    """

    name: str
    phi_n0_m3: float
    n0_cycles_m: float = N0_CYCLES_M
    waviness: float = WAVINESS
    source: str = "user-defined"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise RoadError(f"RoadClass name must be a non-empty str, got {self.name!r}")
        for field, unit in (("phi_n0_m3", "m^3"), ("n0_cycles_m", "cycles/m"),
                            ("waviness", "")):
            v = getattr(self, field)
            if not _is_real(v) or float(v) <= 0.0:
                raise RoadError(
                    f"RoadClass {field} must be a finite number > 0{' ' + unit if unit else ''},"
                    f" got {v!r}")
            object.__setattr__(self, field, float(v))

    def psd_m3(self, n_cycles_m: np.ndarray | float) -> np.ndarray:
        """Eq. (23): Phi(n) = Phi(n0) (n/n0)^-w.

        Parameters
        ----------
        n_cycles_m : (m,) array_like or float
            Spatial frequencies [cycles/m], > 0.

        Returns
        -------
        (m,) ndarray
            PSD of the road elevation [m^2/(cycles/m) = m^3], same shape as the input.
        """
        n = np.asarray(n_cycles_m, dtype=float)
        if not np.all(np.isfinite(n)) or np.any(n <= 0.0):
            raise RoadError("n_cycles_m must be finite and > 0 cycles/m")
        return self.phi_n0_m3 * (n / self.n0_cycles_m) ** (-self.waviness)

    def variance_m2(self, n_min_cycles_m: float, n_max_cycles_m: float) -> float:
        """Analytic integral of Phi(n) over [n_min, n_max]: the road variance [m^2].

        For w = 2 this is ``Phi(n0) n0^2 (1/n_min - 1/n_max)``; for w = 1 it is
        ``Phi(n0) n0 ln(n_max/n_min)``; otherwise
        ``Phi(n0) n0^w (n_max^(1-w) - n_min^(1-w)) / (1-w)``.

        Parameters
        ----------
        n_min_cycles_m, n_max_cycles_m : float
            Band edges [cycles/m], 0 < n_min < n_max.

        Returns
        -------
        float
            Variance of the band-limited road elevation [m^2].
        """
        lo, hi = n_min_cycles_m, n_max_cycles_m
        if not (_is_real(lo) and _is_real(hi)) or not 0.0 < lo < hi:
            raise RoadError(f"band must satisfy 0 < n_min < n_max cycles/m, got [{lo!r}, {hi!r}]")
        w, n0, p0 = self.waviness, self.n0_cycles_m, self.phi_n0_m3
        if w == 1.0:
            return p0 * n0 * math.log(hi / lo)
        return p0 * n0**w * (hi ** (1.0 - w) - lo ** (1.0 - w)) / (1.0 - w)

    def describe(self) -> str:
        """One line: name, Phi(n0), n0, w and source."""
        return (f"road class {self.name}: Phi(n0) = {self.phi_n0_m3:.6g} m^3 at "
                f"n0 = {self.n0_cycles_m:g} cycles/m, w = {self.waviness:g} ({self.source})")


_PAPER = "paper Table 3"
_ISO = "ISO 8608 geometric class mean"

#: The paper's Table 3 classes (the project's default names "A".."D").
PAPER_CLASSES: Mapping[str, RoadClass] = MappingProxyType({
    "A": RoadClass("A", 8e-6, source=_PAPER),
    "B": RoadClass("B", 16e-6, source=_PAPER),
    "C": RoadClass("C", 128e-6, source=_PAPER),
    "D": RoadClass("D", 512e-6, source=_PAPER),
})

#: ISO 8608 classes A..H at the geometric mean Gd(n0) of each class ("ISO-A".."ISO-H").
ISO_CLASSES: Mapping[str, RoadClass] = MappingProxyType({
    f"ISO-{letter}": RoadClass(f"ISO-{letter}", 16e-6 * 4.0**k, source=_ISO)
    for k, letter in enumerate("ABCDEFGH")
})

#: Every named class, paper's first (keys are the canonical upper-case names).
ROAD_CLASSES: Mapping[str, RoadClass] = MappingProxyType({**PAPER_CLASSES, **ISO_CLASSES})


def road_class_names() -> tuple[str, ...]:
    """The canonical class names: ``("A", "B", "C", "D", "ISO-A", ..., "ISO-H")``."""
    return tuple(ROAD_CLASSES)


def road_class(name: str | RoadClass) -> RoadClass:
    """Look a road class up by name, case-insensitively.

    Parameters
    ----------
    name : str or RoadClass
        ``"A"``..``"D"`` (paper Table 3) or ``"ISO-A"``..``"ISO-H"`` (ISO 8608), any case.
        A :class:`RoadClass` is returned unchanged.

    Returns
    -------
    RoadClass

    Raises
    ------
    RoadError
        If the name is unknown or not a string; the message lists the valid names.
    """
    if isinstance(name, RoadClass):
        return name
    valid = ", ".join(ROAD_CLASSES)
    if not isinstance(name, str):
        raise RoadError(f"road class must be a name (str), got {name!r}; valid: {valid}")
    try:
        return ROAD_CLASSES[name.strip().upper()]
    except KeyError:
        raise RoadError(
            f"unknown road class {name!r}; valid names (case-insensitive): {valid}") from None


def psd_m3(n_cycles_m: np.ndarray | float, road: str | RoadClass = "B") -> np.ndarray:
    """Eq. (23) for a named class: Phi(n) [m^3] at spatial frequencies ``n_cycles_m``.

    Parameters
    ----------
    n_cycles_m : (m,) array_like or float
        Spatial frequencies [cycles/m], > 0.
    road : str or RoadClass, optional
        Road class (see :func:`road_class`). Default ``"B"`` (paper).

    Returns
    -------
    (m,) ndarray
        PSD [m^2/(cycles/m)], same shape as ``n_cycles_m``.
    """
    return road_class(road).psd_m3(n_cycles_m)

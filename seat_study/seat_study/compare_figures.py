"""Figures of ``seatstack study --compare`` (rows of :mod:`seat_study.compare`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .plotting import comfort_band_shading, new_figure, save
from .compare_drives import STROKE_LIMIT_M, CompareScenario, controllers_of, drive

__all__ = ["write_compare_figures"]

_COLOURS = {"passive": "#d62728", "skyhook": "#ff7f0e", "pid": "#8c564b", "lqr": "#1f77b4",
            "lqr-paper": "#17becf", "mpc": "#2ca02c", "lqg": "#9467bd"}


def _colour(c: str) -> str:
    return _COLOURS.get(c, "#7f7f7f")


def write_compare_figures(rows: list[dict], out: Path) -> list[Path]:
    paths = []
    if any(r["set"] == "random" for r in rows):
        paths.append(_aw_random(rows, out))
    if any(r["set"].startswith("hump") for r in rows):
        paths.append(_hump_strokes(rows, out))
        paths.append(_hump_timeseries(rows, out))
    paths.append(_limits(rows, out))
    return paths


def _aw_random(rows, out: Path) -> Path:
    rnd = [r for r in rows if r["set"] == "random"]
    keys = sorted({(r["road_class"], r["speed_kmh"]) for r in rnd})
    fig, axes = new_figure(w=9.0, h=3.8)
    ax = axes[0][0]
    x = np.arange(len(keys))
    top = 0.0
    for c in controllers_of(rnd):
        y = [np.mean([r["aw_rms"] for r in rnd if (r["road_class"], r["speed_kmh"],
                                                  r["controller"]) == (*k, c)]) for k in keys]
        top = max(top, max(y))
        dashed = c == "lqr"               # the MPC lies on it: draw it on top, dashed
        ax.plot(x, y, "x--" if dashed else "o-", ms=3.5, lw=1.0, color=_colour(c), label=c,
                zorder=3 if dashed else 2)
    comfort_band_shading(ax, top * 1.15)
    ax.set_xticks(x, [f"{k[0]} {k[1]:g}" for k in keys], rotation=45, fontsize=7)
    ax.set_xlabel("road class and speed [km/h]")
    ax.set_ylabel("weighted RMS a_w [m/s²]")
    ax.set_title("Random roads: a_w per scenario (ISO 2631-1 Table 4 bands shaded)")
    ax.legend(fontsize=7, ncol=3)
    return save(fig, out / "compare_aw_random.png")


def _hump_strokes(rows, out: Path) -> Path:
    sets = [s for s in ("hump", "hump-worn") if any(r["set"] == s for r in rows)]
    fig, axes = new_figure(1, len(sets), w=9.0, h=3.6)
    for ax, kind in zip(axes[0], sets):
        hm = [r for r in rows if r["set"] == kind]
        keys = sorted({(r["hump_height_m"], r["speed_kmh"]) for r in hm})
        ctrls = controllers_of(hm)
        x = np.arange(len(keys))
        wbar = 0.8 / len(ctrls)
        for i, c in enumerate(ctrls):
            y = [next(r["peak_stroke_m"] for r in hm if (r["hump_height_m"], r["speed_kmh"],
                                                        r["controller"]) == (*k, c)) * 1e3
                 for k in keys]
            ax.bar(x + (i - (len(ctrls) - 1) / 2) * wbar, y, wbar, color=_colour(c), label=c)
        ax.axhline(STROKE_LIMIT_M * 1e3, color="k", lw=0.8, ls="--")
        ax.text(x[-1] + 0.5, STROKE_LIMIT_M * 1e3, "end stop", ha="right", va="bottom",
                fontsize=7)
        ax.set_xticks(x, [f"{k[0] * 1e3:.0f}/{k[1]:g}" for k in keys], fontsize=7)
        ax.set_xlabel("hump height [mm] / speed [km/h]")
        ax.set_ylabel("peak stroke |z1 - z2| [mm]")
        ax.set_title("new seat" if kind == "hump" else "worn seat (k1, c1 at 80 %)", fontsize=9)
    axes[0][0].legend(fontsize=7, ncol=2)
    return save(fig, out / "compare_hump_stroke.png")


def _hump_timeseries(rows, out: Path) -> Path:
    """The stroke over the hardest hump (highest peak stroke of the LQR), per controller."""
    hm = [r for r in rows if r["set"].startswith("hump")]
    ref = [r for r in hm if r["controller"] == "lqr"] or hm
    worst = max(ref, key=lambda r: r["peak_stroke_m"])
    cs = CompareScenario(worst["set"], worst["road_class"], worst["speed_kmh"],
                         80.0, worst["seed"], worst["hump_height_m"])
    t0, t1 = cs.event_window_s()
    fig, axes = new_figure(2, 1, w=8.0, h=2.5, sharex=True)
    axes = axes[:, 0]
    for c in controllers_of(hm):
        x, u, _acc, _z, _p = drive(cs, c)
        t = np.arange(len(u)) * 1e-3
        sel = (t >= t0 - 0.5) & (t <= t1)
        axes[0].plot(t[sel], (x[sel, 0] - x[sel, 2]) * 1e3, color=_colour(c), lw=0.9, label=c)
        axes[1].plot(t[sel], u[sel], color=_colour(c), lw=0.9)
    for s in (1, -1):
        axes[0].axhline(s * STROKE_LIMIT_M * 1e3, color="k", lw=0.8, ls="--")
    axes[0].set_ylabel("stroke z1 - z2 [mm]")
    axes[1].set_ylabel("command u [-]")
    axes[1].set_xlabel("time [s]")
    seat = "worn seat" if cs.worn else "new seat"
    axes[0].set_title(f"{cs.hump_height_m * 1e3:.0f} mm round-top hump at {cs.speed_kmh:g} "
                      f"km/h, {seat}: end stops dashed", fontsize=9)
    axes[0].legend(fontsize=7, ncol=3)
    return save(fig, out / "compare_hump_timeseries.png")


def _limits(rows, out: Path) -> Path:
    sets = [s for s in ("random", "hump", "hump-worn") if any(r["set"] == s for r in rows)]
    ctrls = controllers_of(rows)
    fig, axes = new_figure(1, 3, w=10.0, h=3.4)
    axes = axes[0]
    x = np.arange(len(ctrls))
    wbar = 0.8 / len(sets)
    for j, s in enumerate(sets):
        sel = [r for r in rows if r["set"] == s]
        off = (j - (len(sets) - 1) / 2) * wbar
        axes[0].bar(x + off, [max(r["u_max_abs"] for r in sel if r["controller"] == c)
                              for c in ctrls], wbar, label=s)
        axes[1].bar(x + off, [100 * np.mean([r["saturated_share"] for r in sel
                                             if r["controller"] == c]) for c in ctrls], wbar)
        axes[2].bar(x + off, [min(r["tyre_force_min_n"] for r in sel
                                  if r["controller"] == c) / 1e3 for c in ctrls], wbar)
    for ax, lab in zip(axes, ("peak |u| [-]", "saturated [% of steps]",
                              "tyre load minimum [kN]")):
        ax.set_xticks(x, ctrls, fontsize=7, rotation=30)
        ax.set_ylabel(lab)
    axes[0].legend(fontsize=7)
    return save(fig, out / "compare_limits.png")

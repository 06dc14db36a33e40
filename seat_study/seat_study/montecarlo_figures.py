"""Figures of ``seatstack study --monte-carlo`` (rows of :class:`.montecarlo_run.McResult`).

- ``mc_aw.png``: the a_w distribution per controller (empirical CDF, where the Table 4
  bands begin), and beside it a_w / a_w(passive) per active controller (box: quartiles,
  whiskers 5-95 %);
- ``mc_params.png``: a_w / a_w(passive) against each drawn value (a_w itself without
  ``passive``), one colour per controller.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from seat_control.comfort.bands import BANDS

from .plotting import BAND_COLORS, new_figure, save
from .montecarlo import PARAMETERS

__all__ = ["write_monte_carlo_figures"]

_COLOURS = {"passive": "#d62728", "skyhook": "#ff7f0e", "pid": "#8c564b", "lqr": "#1f77b4",
            "lqr-paper": "#17becf", "mpc": "#2ca02c", "lqg": "#9467bd"}


def _colour(c: str) -> str:
    return _COLOURS.get(c, "#7f7f7f")


def _aw(rows, c) -> np.ndarray:
    return np.array([r["results"][c]["aw_rms"] for r in rows], dtype=float)


def write_monte_carlo_figures(rows: list[dict], controllers, out: Path) -> list[Path]:
    return [_distribution(rows, list(controllers), out), _parameters(rows, list(controllers),
                                                                     out)]


def _distribution(rows, ctrls, out: Path) -> Path:
    active = [c for c in ctrls if c != "passive"]
    ratio = "passive" in ctrls and active
    fig, axes = new_figure(1, 2 if ratio else 1, w=10.0 if ratio else 6.5, h=3.8)
    ax = axes[0][0]
    top = 0.0
    for c in ctrls:
        a = np.sort(_aw(rows, c))
        top = max(top, a[-1])
        ax.step(a, np.arange(1, len(a) + 1) / len(a), where="post", color=_colour(c), lw=1.2,
                label=c)
    lo = min(np.min(_aw(rows, c)) for c in ctrls)
    for (name, b_lo, _hi), colour in zip(BANDS, BAND_COLORS):
        if lo * 0.8 < b_lo < top * 1.2:     # where each Table 4 band begins
            ax.axvline(b_lo, color=colour, lw=0.8, ls=":")
            ax.text(b_lo, 0.02, f" {name}", rotation=90, fontsize=6, color=colour,
                    va="bottom", ha="right")
    ax.set_xscale("log")
    ax.set_xlim(lo * 0.8, top * 1.2)
    ax.set_xlabel("weighted RMS a_w [m/s²] (dotted: where a Table 4 band begins)")
    ax.set_ylabel("share of scenarios with a_w at most x")
    ax.set_title(f"a_w over {len(rows)} drawn scenarios", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    if ratio:
        ax = axes[0][1]
        ref = _aw(rows, "passive")
        data = [_aw(rows, c) / ref for c in active]
        bp = ax.boxplot(data, whis=(5, 95), showfliers=True, patch_artist=True,
                        flierprops={"markersize": 2.5})
        for patch, c in zip(bp["boxes"], active):
            patch.set_facecolor(_colour(c))
            patch.set_alpha(0.5)
        ax.set_xticks(np.arange(1, len(active) + 1), active)
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_ylim(0, max(1.05, max(float(np.max(d)) for d in data) * 1.05))
        ax.set_ylabel("a_w / a_w(passive), same scenario [-]")
        ax.set_title("against the passive seat (box: quartiles, whiskers 5-95 %)",
                     fontsize=9)
    return save(fig, out / "mc_aw.png")


def _parameters(rows, ctrls, out: Path) -> Path:
    ratio = "passive" in ctrls and len(ctrls) > 1
    shown = [c for c in ctrls if c != "passive"] if ratio else ctrls
    ref = _aw(rows, "passive") if ratio else 1.0
    fig, axes = new_figure(1, len(PARAMETERS), w=11.0, h=3.2, sharey=True)
    for ax, (key, label) in zip(axes[0], PARAMETERS):
        v = np.array([r[key] for r in rows], dtype=float)
        for c in shown:
            ax.plot(v, _aw(rows, c) / ref, "o", ms=2.5, alpha=0.7, color=_colour(c), label=c)
        ax.set_xlabel(label)
    axes[0][0].set_ylabel("a_w / a_w(passive) [-]" if ratio else "a_w [m/s²]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("what the drawn values do to each controller's a_w", fontsize=9)
    return save(fig, out / "mc_params.png")

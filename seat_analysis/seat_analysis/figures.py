"""PNG figures of one analysed bag, and overlays of several (paper Fig. 7 and Fig. 8 style).

Per bag: ``timeseries.png`` (seat acceleration raw and weighted, displacement, velocity,
command, actuator force), ``psd.png`` (raw and weighted acceleration PSD, Fig. 7),
``running_rms.png`` (1 s running RMS with the Table 4 comfort bands), ``tyre_force.png`` and
``timing.png`` (histograms of the state -> command latency and of the plant period).
Several bags: ``compare_psd.png``, ``compare_running_rms.png`` and ``compare_aw_rms.png``
(a_w RMS against speed per controller, with the bands: Fig. 8). Panels whose topic was not
recorded say so instead of plotting nothing.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seat_sim.params import TABLE1

from seat_study.plotting import comfort_band_shading, new_figure, psd_raw_weighted
from .extract import RunData
from .metrics import ComfortResult
from .timing import LoopTiming

__all__ = ["BagFigures", "bag_figures", "comparison_figures", "envelope", "MAX_POINTS"]

#: Most points drawn per line; longer series are drawn as their min/max envelope.
MAX_POINTS = 20000


@dataclass
class BagFigures:
    """The analysed pieces of one bag the figures are drawn from."""

    label: str
    run: RunData | None          # None once the per-bag figures are drawn (frees memory)
    comfort: ComfortResult
    timing: LoopTiming


def _figure(nrows: int = 1, ncols: int = 1, **kw):
    """:func:`new_figure` with constrained layout (one layout pass while saving)."""
    return new_figure(nrows, ncols, layout="constrained", **kw)


def save(fig, path: Path) -> Path:
    """Write a PNG (110 dpi, as the study's figures) and close the figure."""
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS):
    """``(t, y)`` reduced to at most ``max_points`` by keeping each bucket's min and max."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.size
    if n <= max_points:
        return t, y
    b = max(1, n // (max_points // 2))
    m = n // b * b
    yb = y[:m].reshape(-1, b)
    tb = t[:m].reshape(-1, b)
    lo, hi = yb.argmin(axis=1), yb.argmax(axis=1)
    first = np.minimum(lo, hi)
    second = np.maximum(lo, hi)
    rows = np.arange(yb.shape[0])
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return tt, yy


def _absent(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"{what} not recorded", transform=ax.transAxes, ha="center",
            va="center", color="0.4")
    ax.set_yticks([])


def _plot(ax, t, y, **kw) -> None:
    tt, yy = envelope(t, y)
    ax.plot(tt, yy, lw=0.7, **kw)


def timeseries(b: BagFigures, path: Path) -> Path:
    c, d = b.comfort, b.run
    fig, axes = _figure(5, 1, h=1.9, sharex=True)
    ax = axes[0, 0]
    _plot(ax, c.t_s, c.a_m_s2, label="raw (g removed)", color="0.55")
    _plot(ax, c.t_s, c.aw_m_s2, label="Wk-weighted", color="C0")
    ax.set_ylabel("accel. [m/s²]")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    ax.set_title(f"{b.label}: seat acceleration, state and command", fontsize=9)
    have_x = d.x.shape[0] > 0
    if have_x:
        _plot(axes[1, 0], d.state_t, d.x[:, 0] * 1e3, label="seat z1", color="C0")
        _plot(axes[1, 0], d.state_t, d.x[:, 2] * 1e3, label="body z2", color="C1")
        axes[1, 0].legend(loc="upper right", fontsize=7, ncol=2)
        _plot(axes[2, 0], d.state_t, d.x[:, 1], label="seat ż1", color="C0")
        _plot(axes[2, 0], d.state_t, d.x[:, 3], label="body ż2", color="C1")
        axes[2, 0].legend(loc="upper right", fontsize=7, ncol=2)
        _plot(axes[4, 0], d.state_t, d.x[:, 6], color="C3")
    else:
        for i, what in ((1, "displacement (state)"), (2, "velocity (state)"),
                        (4, "actuator force (state)")):
            _absent(axes[i, 0], what)
    axes[1, 0].set_ylabel("displ. [mm]")
    axes[2, 0].set_ylabel("velocity [m/s]")
    if d.u.size:
        _plot(axes[3, 0], (d.cmd_stamp_ns - d.t0_ns) * 1e-9, d.u, color="C2")
        axes[3, 0].set_ylim(-1.05, 1.05)
    else:
        _absent(axes[3, 0], "command")
    axes[3, 0].set_ylabel("command u [-]")
    axes[4, 0].set_ylabel("force Fa [N]")
    axes[4, 0].set_xlabel("time from the first accelerometer stamp [s]")
    for a in axes[:, 0]:
        a.grid(alpha=0.3)
    return save(fig, path)


def psd(b: BagFigures, path: Path, f_max_hz: float = 20.0) -> Path:
    c = b.comfort
    f, p_raw, p_w = psd_raw_weighted(c.a_grid_m_s2, c.fs_hz)
    gaps = c.a_grid_m_s2.size != c.a_m_s2.size
    fig, axes = _figure(1, 1, h=3.4)
    ax = axes[0, 0]
    sel = f <= f_max_hz
    ax.plot(f[sel], p_raw[sel], label="raw", color="0.4")
    ax.plot(f[sel], p_w[sel], label="Wk-weighted", color="C0")
    ax.axvspan(4, 8, color="C3", alpha=0.06, lw=0)
    ax.text(6, 0.97, "4–8 Hz", transform=ax.get_xaxis_transform(), ha="center", va="top",
            fontsize=7, color="C3")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD [(m/s²)²/Hz]")
    ax.set_title(f"{b.label}: PSD of the seat acceleration (Welch, "
                 f"{min(8.0, c.a_grid_m_s2.size / c.fs_hz):.3g} s segments"
                 f"{'; gaps interpolated' if gaps else ''})", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)


def running(b: BagFigures, path: Path) -> Path:
    c, d = b.comfort, b.run
    fig, axes = _figure(1, 1, h=3.4)
    ax = axes[0, 0]
    ymax = max(0.4, float(np.max(c.running_m_s2)) * 1.15 if c.running_m_s2.size else 0.4)
    comfort_band_shading(ax, ymax)
    _plot(ax, c.running_t_s, c.running_m_s2, label="running RMS, τ = 1 s (recomputed)",
          color="C0")
    live = d.metrics.get("running_rms")
    if live is not None and len(live[1]):
        ax.plot(live[0], live[1], ".", ms=2.5, color="C1", label="running RMS (live monitor)")
    ax.axhline(c.metrics.aw_rms, color="k", lw=0.8, ls="--",
               label=f"a_w RMS = {c.metrics.aw_rms:.3f} m/s²")
    ax.set_ylim(0, ymax)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("a_w [m/s²]")
    ax.set_title(f"{b.label}: running RMS of the weighted acceleration, Table 4 bands",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    return save(fig, path)


def tyre(b: BagFigures, path: Path) -> Path:
    d = b.run
    fig, axes = _figure(1, 1, h=3.0)
    ax = axes[0, 0]
    z_st = TABLE1.static_tyre_force_n
    if d.tyre_force_n.size:
        t, f, src = (d.tyre_stamp_ns - d.t0_ns) * 1e-9, d.tyre_force_n, "/bus/tyre_force"
    elif d.tyre_dyn.size:
        t, f, src = d.state_t, d.tyre_dyn, "state, wheel effort"
    else:
        t = f = None
        _absent(ax, "tyre force")
    if f is not None:
        _plot(ax, t, f * 1e-3, color="C4", label=f"Z_dyn ({src})")
        if np.nanmin(f) < -0.5 * z_st:           # near loss of contact: show the limit
            ax.axhline(-z_st * 1e-3, color="C3", lw=0.8, ls="--",
                       label=f"loss of contact (−Z_st = −{z_st / 1e3:.1f} kN)")
        else:
            ax.text(0.01, 0.03, f"loss of contact at −Z_st = −{z_st / 1e3:.1f} kN "
                    f"(min Z_dyn {np.nanmin(f) / 1e3:.1f} kN)", transform=ax.transAxes,
                    fontsize=7, color="C3")
        ax.legend(fontsize=7, loc="upper right")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("dynamic tyre force [kN]")
    ax.set_title(f"{b.label}: dynamic tyre force", fontsize=9)
    ax.grid(alpha=0.3)
    return save(fig, path)


def _hist(ax, v: np.ndarray, color: str, label: str) -> None:
    v = v[np.isfinite(v)]
    if v.size == 0:
        _absent(ax, label)
        return
    hi = float(np.percentile(v, 99.9))
    lo = min(0.0, float(v.min()))
    bins = np.linspace(lo, max(hi, lo + 1e-3) * 1.05, 80)
    ax.hist(np.clip(v, lo, bins[-1]), bins=bins, color=color, alpha=0.85)
    ax.set_yscale("log")
    p50, p99 = np.percentile(v, [50, 99])
    for q, ls in ((p50, "-"), (p99, "--")):
        ax.axvline(q, color="k", lw=0.8, ls=ls)
    ax.text(0.98, 0.95, f"p50 {p50:.3f} ms\np99 {p99:.3f} ms\nmax {v.max():.3f} ms\n"
            f"n = {v.size}", transform=ax.transAxes, ha="right", va="top", fontsize=7)


def timing(b: BagFigures, path: Path) -> Path:
    t = b.timing
    fig, axes = _figure(1, 2, w=9.0, h=3.2)
    _hist(axes[0, 0], t.latency_ms, "C2", "state -> command latency")
    axes[0, 0].set_xlabel("state → command latency [ms] (recorder receive times)")
    axes[0, 0].set_ylabel("count")
    _hist(axes[0, 1], t.period_ms, "C0", "plant period")
    axes[0, 1].set_xlabel(f"plant period [ms] ({t.period_source or 'no state'})")
    fig.suptitle(f"{b.label}: loop timing (last bin holds everything above p99.9)",
                 fontsize=9)
    return save(fig, path)


def bag_figures(b: BagFigures, out: Path) -> dict[str, Path]:
    """Write the per-bag figures into ``out``; return {name: path}."""
    out.mkdir(parents=True, exist_ok=True)
    return {
        "timeseries": timeseries(b, out / "timeseries.png"),
        "psd": psd(b, out / "psd.png"),
        "running_rms": running(b, out / "running_rms.png"),
        "tyre_force": tyre(b, out / "tyre_force.png"),
        "timing": timing(b, out / "timing.png"),
    }


def _style(i: int, scen: dict) -> dict:
    passive = (scen.get("controller") or "").lower() == "passive"
    return {"color": f"C{i % 10}", "ls": "--" if passive else "-"}


def comparison_figures(bags: list[BagFigures], scenarios: list[dict], out: Path,
                       f_max_hz: float = 10.0) -> dict[str, Path]:
    """Overlays of several bags: PSDs (Fig. 7), running RMS, a_w RMS vs speed (Fig. 8)."""
    out.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path] = {}
    fig, axes = _figure(1, 2, w=10.0, h=3.6)
    for i, (b, s) in enumerate(zip(bags, scenarios)):
        f, p_raw, p_w = psd_raw_weighted(b.comfort.a_grid_m_s2, b.comfort.fs_hz)
        sel = f <= f_max_hz
        axes[0, 0].plot(f[sel], p_raw[sel], label=b.label, **_style(i, s))
        axes[0, 1].plot(f[sel], p_w[sel], label=b.label, **_style(i, s))
    for ax, what in zip(axes[0], ("raw", "Wk-weighted")):
        ax.set_title(f"PSD of the {what} seat acceleration", fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("PSD [(m/s²)²/Hz]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    figs["compare_psd"] = save(fig, out / "compare_psd.png")

    fig, axes = _figure(1, 1, h=3.6)
    ax = axes[0, 0]
    ymax = 0.4
    for i, (b, s) in enumerate(zip(bags, scenarios)):
        c = b.comfort
        if c.running_m_s2.size:
            _plot(ax, c.running_t_s, c.running_m_s2, label=b.label, **_style(i, s))
            ymax = max(ymax, float(c.running_m_s2.max()) * 1.15)
    comfort_band_shading(ax, ymax)
    ax.set_ylim(0, ymax)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("running RMS a_w [m/s²]")
    ax.set_title("Running RMS (τ = 1 s) of the weighted acceleration", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    figs["compare_running_rms"] = save(fig, out / "compare_running_rms.png")

    fig, axes = _figure(1, 1, h=3.6)
    ax = axes[0, 0]
    aw = [b.comfort.metrics.aw_rms for b in bags]
    ymax = max(0.4, max(aw) * 1.25)
    comfort_band_shading(ax, ymax)
    speeds = [s.get("speed_kmh") for s in scenarios]
    if all(v is not None for v in speeds) and len(set(speeds)) > 1:
        groups: dict[tuple, list[int]] = {}
        for i, s in enumerate(scenarios):
            groups.setdefault((s.get("road_class"), s.get("controller")), []).append(i)
        for j, ((road, ctrl), idx) in enumerate(sorted(groups.items(), key=str)):
            idx = sorted(idx, key=lambda i: speeds[i])
            ls = "--" if (ctrl or "").lower() == "passive" else "-"
            ax.plot([speeds[i] for i in idx], [aw[i] for i in idx], marker="o", ls=ls,
                    color=f"C{j % 10}", label=f"road {road}, {ctrl}")
        ax.set_xlabel("bus speed [km/h]")
    else:
        x = np.arange(len(bags))
        ax.bar(x, aw, color=[f"C{i % 10}" for i in range(len(bags))], alpha=0.85)
        ax.set_xticks(x, [b.label for b in bags], rotation=15, fontsize=7)
        for i, v in enumerate(aw):
            ax.text(i, v, f"{v:.3f}", ha="center", va="bottom", fontsize=7)
    ax.set_ylim(0, ymax)
    ax.set_ylabel("a_w RMS [m/s²]")
    ax.set_title("RMS of the weighted vertical acceleration (recomputed from the raw "
                 "accelerometer)", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    figs["compare_aw_rms"] = save(fig, out / "compare_aw_rms.png")
    return figs

"""The study's figures, numbered as in the paper (Fig. 3 to 14)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from road_profile.iso8608 import road_class
from road_profile.synthesis import RoadSpec, SyntheticRoad
from seat_control.comfort.weighting import wk_magnitude_analog, wk_sos
from seat_sim.model import FA, Z1, Z1D

from .plotting import comfort_band_shading, new_figure, psd_raw_weighted, save
from .runner import FIGURE_SCENARIOS, StudyResult

__all__ = ["write_figures"]

_STYLE = {"passive": dict(color="#d62728", lw=0.8), "active": dict(color="#1f77b4", lw=0.8)}


def write_figures(res: StudyResult, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [_fig3_road(res, out), _fig4_wk(out)]
    ex = res.examples
    figs = [(c, float(v)) for c, v in FIGURE_SCENARIOS if (c, float(v), "passive") in ex]
    if figs:
        paths.append(_timeseries(res, figs, out, "fig05_tyre_force.png", "tyre force Z [kN]",
                                 lambda r: r.tyre_force_n / 1e3, both=True,
                                 decorate=_tyre_contact))
        at60 = [(c, 60.0) for c in res.config.classes if (c, 60.0, "passive") in ex] or figs
        paths.append(_timeseries(res, at60, out, "fig06_acceleration.png",
                                 "seat acceleration [m/s²]", lambda r: r.trajectory.accel))
        paths.append(_fig7_psd(res, out))
        paths.append(_timeseries(res, figs, out, "fig09a_displacement.png", "z1 [m]",
                                 lambda r: r.trajectory.x[:, Z1]))
        paths.append(_timeseries(res, figs, out, "fig09b_velocity.png", "ż1 [m/s]",
                                 lambda r: r.trajectory.x[:, Z1D]))
        paths.append(_timeseries(res, figs, out, "fig11_control_signal.png", "u [-]",
                                 lambda r: r.trajectory.u, passive=False))
        paths.append(_timeseries(res, figs, out, "fig12_active_force.png", "Fa [N]",
                                 lambda r: r.trajectory.x[:, FA], passive=False))
    paths.append(_vs_speed(res, out, "aw_rms", "weighted RMS a_w [m/s²]", "fig08_aw_rms.png",
                           bands=True))
    paths.append(_vs_speed(res, out, "z1_rms", "RMS z1 [m]", "fig10a_z1_rms.png"))
    paths.append(_vs_speed(res, out, "z1dot_rms", "RMS ż1 [m/s]", "fig10b_z1dot_rms.png"))
    if res.wear:
        paths.append(_sweep(res.wear, "wear_factor", "k1, c1 [% of nominal]", out,
                            "fig13_seat_wear.png", scale=100))
    if res.mass:
        paths.append(_sweep(res.mass, "driver_mass_kg", "driver mass [kg]", out,
                            "fig14_driver_mass.png"))
    return paths


def _fig3_road(res: StudyResult, out: Path) -> Path:
    fig, ax = new_figure(1, 2, w=11, h=3.6)
    seed = res.config.seeds[0]
    x = np.linspace(0, res.config.distance_m, 5001)
    for c in res.config.classes:
        road = SyntheticRoad(RoadSpec(road_class=c, seed=seed))
        ax[0, 0].plot(x, road.elevation_m(x), lw=0.7, label=f"class {c}")
        n = road.n_cycles_m
        ax[0, 1].loglog(n, road_class(c).psd_m3(n), lw=1.0, label=f"class {c} (eq. 23)")
    ax[0, 0].set(xlabel="distance [m]", ylabel="ζ [m]", title=f"Fig. 3a road profiles (seed {seed})")
    ax[0, 1].set(xlabel="spatial frequency n [cycles/m]", ylabel="Φ(n) [m³]",
                 title="Fig. 3b ISO 8608 PSD")
    for a in ax[0]:
        a.legend(fontsize=7)
        a.grid(alpha=0.3, which="both")
    return save(fig, out / "fig03_road.png")


def _fig4_wk(out: Path) -> Path:
    from scipy.signal import sosfreqz
    fig, ax = new_figure(w=6.5, h=3.6)
    f = np.logspace(-1, np.log10(400), 400)
    ax[0, 0].loglog(f, wk_magnitude_analog(f), label="Wk, Annex A (analog)")
    ff, h = sosfreqz(wk_sos(1000.0), worN=f, fs=1000.0)
    ax[0, 0].loglog(ff, np.abs(h), "--", label="bilinear SOS, fs = 1 kHz")
    ax[0, 0].set(xlabel="frequency [Hz]", ylabel="|Wk|", title="Fig. 4a frequency weighting Wk",
                 ylim=(1e-3, 2))
    ax[0, 0].grid(alpha=0.3, which="both")
    ax[0, 0].legend(fontsize=8)
    return save(fig, out / "fig04_wk.png")


def _timeseries(res, scen, out, name, ylabel, get, passive=True, both=True,
                decorate=None) -> Path:
    """One panel per (class, speed); ``decorate(ax, runs)`` may add to a panel, given its
    {suspension: RunResult}."""
    fig, axes = new_figure(len(scen), 1, w=8, h=2.2, sharex=False)
    for ax, (c, v) in zip(axes[:, 0], scen):
        runs = {}
        for susp in (("passive", "active") if passive else ("active",)):
            r = runs[susp] = res.examples[(c, v, susp)]
            ax.plot(r.distance_m, get(r), label=susp, **_STYLE[susp])
        ax.set(ylabel=ylabel, title=f"class {c}, {v:g} km/h")
        if decorate is not None:
            decorate(ax, runs)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("distance [m]")
    return save(fig, out / name)


def _tyre_contact(ax, runs: dict) -> None:
    """Fig. 5: the line Z = 0 (loss of contact) and, in the title, each run's minimum and
    its time off the road."""
    ax.axhline(0.0, color="k", lw=0.6, ls=":")
    text = "; ".join(f"{s}: min {r.summary['tyre_force_min'] / 1e3:.1f} kN, off the road "
                     f"{r.summary['tyre_off_road_s'] * 1e3:.0f} ms" for s, r in runs.items())
    ax.set_title(f"{ax.get_title()} ({text})", fontsize=8)


def _fig7_psd(res: StudyResult, out: Path) -> Path:
    scen = [(c, v) for c, v in (("B", 100.0), ("D", 60.0)) if (c, v, "passive") in res.examples]
    fig, axes = new_figure(1, max(1, len(scen)), w=11, h=3.6)
    for ax, (c, v) in zip(axes[0], scen):
        for susp in ("passive", "active"):
            r = res.examples[(c, v, susp)]
            f, pr, pw = psd_raw_weighted(r.trajectory.accel, 1.0 / r.trajectory.dt_s)
            ax.semilogy(f, pr, label=f"{susp} raw", **_STYLE[susp])
            ax.semilogy(f, pw, "--", label=f"{susp} weighted", **_STYLE[susp])
        ax.set(xlim=(0, 10), xlabel="frequency [Hz]", ylabel="PSD [(m/s²)²/Hz]",
               title=f"Fig. 7 class {c}, {v:g} km/h")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save(fig, out / "fig07_psd.png")


def _vs_speed(res: StudyResult, out: Path, key: str, ylabel: str, name: str,
              bands: bool = False) -> Path:
    fig, ax = new_figure(w=7.5, h=4.2)
    a = ax[0, 0]
    ymax = 0.0
    colors = dict(zip(res.config.classes, ("#1f77b4", "#2ca02c", "#ff7f0e", "#d62728",
                                           "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")))
    for c in res.config.classes:
        for susp, ls in (("passive", "-"), ("active", "--")):
            rows = [r for r in res.runs if r["road_class"] == c and r["suspension"] == susp]
            speeds = sorted({r["speed_kmh"] for r in rows})
            vals = [[r[key] for r in rows if r["speed_kmh"] == v] for v in speeds]
            m = np.array([np.mean(v) for v in vals])
            s = np.array([np.std(v) for v in vals])
            line, = a.plot(speeds, m, ls, marker="o" if susp == "passive" else "s", ms=3,
                           color=colors.get(c), label=f"{c} {susp}")
            if len(vals[0]) > 1:
                a.fill_between(speeds, m - s, m + s, color=line.get_color(), alpha=0.15)
            ymax = max(ymax, float(np.max(m + s)))
    if bands:
        comfort_band_shading(a, ymax)
    title = {"aw_rms": "Fig. 8", "z1_rms": "Fig. 10a", "z1dot_rms": "Fig. 10b"}[key]
    n = len(res.config.seeds)
    a.set(xlabel="bus speed [km/h]", ylabel=ylabel,
          title=f"{title} (mean{' ± 1 s.d.' if n > 1 else ''} over {n} seed{'s' * (n > 1)})",
          ylim=(0, ymax * 1.08))
    a.grid(alpha=0.3)
    a.legend(fontsize=7, ncol=2)
    return save(fig, out / name)


def _sweep(rows: list[dict], key: str, xlabel: str, out: Path, name: str, scale: float = 1
           ) -> Path:
    scen = sorted({(r["road_class"], r["speed_kmh"]) for r in rows})
    fig, axes = new_figure(1, len(scen), w=3.2 * len(scen), h=3.4)
    for ax, (c, v) in zip(axes[0], scen):
        ymax = 0.0
        for susp in ("passive", "active"):
            sel = [r for r in rows if (r["road_class"], r["speed_kmh"], r["suspension"]) ==
                   (c, v, susp)]
            xs = sorted({r[key] for r in sel})
            m = [np.mean([r["aw_rms"] for r in sel if r[key] == x]) for x in xs]
            ax.plot(np.array(xs) * scale, m, marker="o", ms=3, label=susp, **_STYLE[susp])
            ymax = max(ymax, max(m))
        comfort_band_shading(ax, ymax)
        ax.set(title=f"class {c}, {v:g} km/h", xlabel=xlabel, ylabel="a_w RMS [m/s²]",
               ylim=(0, ymax * 1.1))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save(fig, out / name)

"""Small plotting helpers: one figure style, comfort-band shading, raw/weighted PSD."""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import sosfilt, welch  # noqa: E402

from seat_control.comfort.bands import BANDS  # noqa: E402
from seat_control.comfort.weighting import wk_sos  # noqa: E402

__all__ = ["new_figure", "save", "comfort_band_shading", "psd_raw_weighted", "BAND_COLORS"]

BAND_COLORS = ("#2ca02c", "#bcbd22", "#ff7f0e", "#d62728", "#9467bd", "#8c564b")


def new_figure(nrows: int = 1, ncols: int = 1, *, w: float = 7.5, h: float = 3.2, **kw):
    fig, axes = plt.subplots(nrows, ncols, figsize=(w, h * nrows), squeeze=False, **kw)
    return fig, axes


def save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def comfort_band_shading(ax, ymax: float) -> None:
    """Shade the Table 4 comfort bands (they overlap by design) as horizontal spans."""
    for band, color in zip(BANDS, BAND_COLORS):
        lo, hi = band[1], min(band[2], ymax * 1.05)
        if lo >= ymax * 1.05:
            continue
        ax.axhspan(lo, hi, color=color, alpha=0.10, lw=0)
        ax.text(1.005, (lo + hi) / 2, band[0], transform=ax.get_yaxis_transform(),
                fontsize=6, va="center", color=color)


def psd_raw_weighted(accel_m_s2: np.ndarray, fs_hz: float, nperseg_s: float = 8.0):
    """Welch PSD of the raw and Wk-weighted acceleration: (f [Hz], P_raw, P_w [(m/s^2)^2/Hz])."""
    aw = sosfilt(wk_sos(fs_hz), accel_m_s2)
    nper = int(min(len(accel_m_s2), nperseg_s * fs_hz))
    f, p_raw = welch(accel_m_s2, fs=fs_hz, nperseg=nper)
    _, p_w = welch(aw, fs=fs_hz, nperseg=nper)
    return f, p_raw, p_w

"""Plots of a comparison. Every function draws on the ``ax`` it is given and returns it.

- :func:`plot_axis_vs_time`: the paper's Figure 6 — actual versus estimated position along
  one axis over time;
- :func:`plot_residual_vs_time`: the estimate minus the truth along one axis, with the truth's
  ±kσ band around zero (on a position axis of metres a millimetre band cannot be seen; it is
  drawn only where it is at least :data:`MIN_BAND_FRACTION` of the residual axis, and
  otherwise named in the legend with its size);
- :func:`plot_error_histogram`: the distribution of an error, several runs overlaid;
- :func:`plot_error_vs_range`: error against distance from the camera, the range bands
  shaded and labelled.

Plots of more than :data:`MAX_POINTS` samples draw an evenly strided subset (the metrics
always use every sample).
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from numpy.typing import NDArray

from reports.metrics import RANGE_BANDS_M, range_text

MAX_POINTS = 20000

MIN_BAND_FRACTION = 0.01
"""A ±kσ band narrower than this fraction of its axis is not drawn (it would not be seen)."""

BAND_SHADES = ("0.93", "0.86", "0.79")
"""Background shades of the range bands near, medium, far."""


def _stride(n: int, max_points: int = MAX_POINTS) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / max_points))))


def _break_lines(t: NDArray, y: NDArray, group: NDArray) -> tuple[NDArray, NDArray]:
    """Insert NaN between groups so a line is not drawn across a bounce or a gap."""
    cut = np.flatnonzero(np.diff(group) != 0) + 1
    return np.insert(t.astype(float), cut, np.nan), np.insert(y.astype(float), cut, np.nan)


def plot_axis_vs_time(
    ax: Axes,
    t_s: NDArray[np.float64],
    estimate: NDArray[np.float64],
    truth: NDArray[np.float64],
    flight: NDArray[np.int64],
    *,
    axis_name: str = "x",
) -> Axes:
    """Figure 6-style: true and estimated position along one axis against time.

    Parameters
    ----------
    ax : matplotlib Axes
    t_s, estimate, truth, flight : ndarray, shape (N,)
        Time, estimated and true coordinate (m), and the flight of each sample (lines break
        between flights).
    axis_name : str
    """
    s = _stride(len(t_s))
    t, est, tru, fl = t_s[s], estimate[s], truth[s], flight[s]
    tt, line = _break_lines(t, tru, fl)
    ax.plot(tt, line, color="tab:blue", lw=1.2, label="actual (truth)")
    ax.plot(t, est, ".", color="tab:orange", ms=2.5, label="estimated")
    ax.set_ylabel(f"{axis_name} (m)")
    ax.grid(True, alpha=0.3)
    return ax


def plot_residual_vs_time(
    ax: Axes,
    t_s: NDArray[np.float64],
    residual: NDArray[np.float64],
    sigma: NDArray[np.float64],
    flight: NDArray[np.int64],
    *,
    axis_name: str = "x",
    n_sigma: float = 2.0,
) -> bool:
    """Estimate minus truth along one axis against time, with the truth's ±kσ band at zero.

    The band is drawn only when its median half-width is at least :data:`MIN_BAND_FRACTION`
    of the residuals' span; otherwise its size is given in the legend instead.

    Returns
    -------
    bool
        Whether the band was drawn.
    """
    s = _stride(len(t_s))
    t, res, sig, fl = t_s[s], residual[s], sigma[s], flight[s]
    ax.axhline(0.0, color="tab:blue", lw=1.0)
    ax.plot(t, res, ".", color="tab:orange", ms=2.5, label="estimated − actual")
    half = n_sigma * sig
    finite = np.isfinite(res)
    span = float(np.ptp(res[finite])) if finite.sum() > 1 else 0.0
    width = float(np.nanmedian(half)) if np.isfinite(half).any() else 0.0
    drawn = width > 0 and span > 0 and 2 * width >= MIN_BAND_FRACTION * span
    if drawn:
        tt, lo = _break_lines(t, -half, fl)
        _, hi = _break_lines(t, half, fl)
        ax.fill_between(tt, lo, hi, color="tab:blue", alpha=0.3, lw=0,
                        label=f"truth ±{n_sigma:g}σ")
    elif width > 0:
        ax.plot([], [], " ", label=f"truth ±{n_sigma:g}σ: median {1e3 * width:.2g} mm, too "
                                   "thin to draw")
    else:
        ax.plot([], [], " ", label="truth σ = 0 (an exact truth): no band")
    ax.set_ylabel(f"{axis_name} error (m)")
    ax.grid(True, alpha=0.3)
    return drawn


def plot_error_histogram(
    ax: Axes, errors: dict[str, NDArray[np.float64]], *, xlabel: str, bins: int = 40
) -> Axes:
    """Histograms (as densities) of an error for several runs on common bins."""
    finite = {k: v[np.isfinite(v)] for k, v in errors.items()}
    pooled = np.concatenate([v for v in finite.values()] or [np.zeros(0)])
    if len(pooled) == 0:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        return ax
    hi = float(np.quantile(pooled, 0.99)) or 1.0
    edges = np.linspace(0.0, hi, bins + 1)
    for name, v in finite.items():
        ax.hist(np.clip(v, 0, hi), bins=edges, density=True, histtype="step", lw=1.5,
                label=f"{name} (median {np.median(v):.3g})")
    ax.set_xlabel(f"{xlabel}; values above the pooled 99th percentile in the last bin")
    ax.set_ylabel("density")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return ax


def plot_error_vs_range(
    ax: Axes,
    range_m: dict[str, NDArray[np.float64]],
    error: dict[str, NDArray[np.float64]],
    *,
    ylabel: str,
) -> Axes:
    """Error against distance from the camera, per run, with binned medians and the bands."""
    for name in error:
        r, e = range_m[name], error[name]
        ok = np.isfinite(r) & np.isfinite(e)
        r, e = r[ok], e[ok]
        s = _stride(len(r))
        pts = ax.plot(r[s], e[s], ".", ms=2, alpha=0.4)
        if len(r) >= 10:
            edges = np.linspace(r.min(), r.max(), 11)
            k = np.clip(np.digitize(r, edges) - 1, 0, 9)
            centres = 0.5 * (edges[1:] + edges[:-1])
            med = np.array([np.median(e[k == i]) if (k == i).any() else np.nan for i in range(10)])
            ax.plot(centres, med, "-", color=pts[0].get_color(), lw=2, label=f"{name} median")
        else:
            pts[0].set_label(name)
    _shade_range_bands(ax)
    ax.set_xlabel("distance from the camera to the true ball centre (m)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return ax


def _shade_range_bands(ax: Axes) -> None:
    """Shade and label the range bands (near, medium, far) behind the points."""
    x0, x1 = ax.get_xlim()
    for (band, lo, hi), shade in zip(RANGE_BANDS_M, BAND_SHADES, strict=True):
        a, b = max(lo, x0), min(hi, x1)
        if b <= a:
            continue
        ax.axvspan(a, b, color=shade, zorder=0, lw=0, label=f"{band} ({range_text(lo, hi)})")
        ax.text(0.5 * (a + b), 0.015, band, transform=ax.get_xaxis_transform(), ha="center",
                va="bottom", fontsize=7.5, color="0.25")
    ax.set_xlim(x0, x1)

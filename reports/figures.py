"""Plots of a comparison. Every function draws on the ``ax`` it is given and returns it.

- :func:`plot_axis_vs_time`: the paper's Figure 6 — actual versus estimated position along
  one axis over time — with the truth's ±kσ error band;
- :func:`plot_error_histogram`: the distribution of an error, several runs overlaid;
- :func:`plot_error_vs_range`: error against distance from the camera, with the range bands.

Plots of more than :data:`MAX_POINTS` samples draw an evenly strided subset (the metrics
always use every sample).
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from numpy.typing import NDArray

from reports.metrics import RANGE_BANDS_M

MAX_POINTS = 20000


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
    sigma: NDArray[np.float64],
    flight: NDArray[np.int64],
    *,
    axis_name: str = "x",
    n_sigma: float = 2.0,
) -> Axes:
    """Figure 6-style: true and estimated position along one axis against time.

    Parameters
    ----------
    ax : matplotlib Axes
    t_s, estimate, truth, sigma, flight : ndarray, shape (N,)
        Time, estimated and true coordinate (m), the truth's 1σ, and the flight of each sample
        (lines break between flights).
    axis_name : str
    n_sigma : float
        Half-width of the truth's band in σ.
    """
    s = _stride(len(t_s))
    t, est, tru, sig, fl = t_s[s], estimate[s], truth[s], sigma[s], flight[s]
    tt, lo = _break_lines(t, tru - n_sigma * sig, fl)
    _, hi = _break_lines(t, tru + n_sigma * sig, fl)
    ax.fill_between(tt, lo, hi, color="tab:blue", alpha=0.25, lw=0,
                    label=f"truth ±{n_sigma:g}σ")
    tt, line = _break_lines(t, tru, fl)
    ax.plot(tt, line, color="tab:blue", lw=1.2, label="actual")
    ax.plot(t, est, ".", color="tab:orange", ms=2.5, label="estimated")
    ax.set_ylabel(f"{axis_name} (m)")
    ax.grid(True, alpha=0.3)
    return ax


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
    for _, lo, _ in RANGE_BANDS_M[1:]:
        ax.axvline(lo, color="0.4", ls="--", lw=0.8)
    ax.set_xlabel("distance from the camera to the true ball centre (m)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return ax

"""Figure 3 of the paper: trajectories and the decisions of both methods.

"The parabolic trajectory, the 'optimal' direction … in gold, and the parallelepipedic
direction in purple." :func:`plot_decisions` draws one trajectory into a given 3D ``ax``;
:func:`figure3` lays out several side by side and writes the file (Agg canvas, no pyplot, no
global state).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from avoid.decisions.optimal import closest_point, decide_optimal
from avoid.decisions.parallelepiped import Reading, decide_parallelepiped
from avoid.trajectories import as_states, position_at
from hitme.ballistics import G_STANDARD
from hitme.fileio import atomic_path, check_figure_path

GOLD = "#d4a017"
PURPLE = "#7b3fa0"


def plot_decisions(
    ax: Axes,
    p0_m: ArrayLike,
    v0_mps: ArrayLike,
    d_optimal: ArrayLike,
    d_parallelepiped: ArrayLike,
    *,
    g: float = G_STANDARD,
    arrow_m: float = 0.6,
    half_size_m: float | None = None,
    title: str | None = None,
) -> None:
    """Draw one trajectory, its closest point and both decisions into a 3D ``ax``.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
        A 3D axes (``fig.add_subplot(projection="3d")``).
    p0_m, v0_mps : array_like, shape (3,)
        The ball's state in frame P (robot at the origin).
    d_optimal, d_parallelepiped : array_like, shape (3,)
        The two unit directions, drawn from the robot as gold and purple arrows.
    g : float
    arrow_m : float
        Arrow length, metres.
    half_size_m : float, optional
        Draw the parallelepipedic robot's box of half-size R.
    title : str, optional
    """
    p0, v0 = as_states(p0_m, v0_mps)
    cp = closest_point(p0, v0, g)
    t_end = max(1.3 * float(cp.t_s[0]), 0.3)
    t = np.linspace(0.0, t_end, 200)
    path = position_at(p0[0], v0[0], t, g)
    r = cp.r_m[0]
    ax.plot(*path.T, color="0.3", lw=1.5, label="trajectory")
    ax.scatter(*p0[0], color="0.3", s=20, label="state")
    ax.scatter(*r, color="black", marker="x", s=30, label="closest point")
    ax.plot([0, r[0]], [0, r[1]], [0, r[2]], color="0.5", ls=":", lw=1)
    ax.scatter(0, 0, 0, color="red", s=40, label="robot")
    for d, colour, name in ((d_optimal, GOLD, "optimal"),
                            (d_parallelepiped, PURPLE, "parallelepipedic")):
        d = arrow_m * np.asarray(d, dtype=float).reshape(3)
        ax.quiver(0, 0, 0, *d, color=colour, lw=2.5, arrow_length_ratio=0.2, label=name)
    if half_size_m:
        _draw_box(ax, float(half_size_m))
    # The whole path, the robot and an arrow's length around it in every direction.
    _set_cube_limits(ax, np.vstack([path, np.zeros((1, 3)), arrow_m * np.eye(3),
                                    -arrow_m * np.eye(3)]))
    if title:
        ax.set_title(title, fontsize=9)


def _draw_box(ax: Axes, h: float) -> None:
    """The twelve edges of the parallelepipedic robot's box ``[-h, h]^3``, thin purple."""
    for a in (-h, h):
        for b in (-h, h):
            ax.plot([-h, h], [a, a], [b, b], color=PURPLE, lw=0.5, alpha=0.5)
            ax.plot([a, a], [-h, h], [b, b], color=PURPLE, lw=0.5, alpha=0.5)
            ax.plot([a, a], [b, b], [-h, h], color=PURPLE, lw=0.5, alpha=0.5)


def _set_cube_limits(ax: Axes, points_m: NDArray) -> None:
    """Equal limits on the three axes around ``points_m`` (K, 3): a 3D view without distortion."""
    lo, hi = points_m.min(axis=0), points_m.max(axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


def figure3(
    path: str | Path,
    p0_m: ArrayLike,
    v0_mps: ArrayLike,
    *,
    theta: float,
    half_size_m: float = 0.2,
    reading: Reading | str = Reading.CROSS_PLANES,
    g: float = G_STANDARD,
    dpi: int = 120,
    fmt: str | None = None,
) -> None:
    """Write a Figure 3-style picture of a few trajectories and their two decisions.

    ``fmt`` is the image format (default: ``path``'s suffix; given when ``path`` is a staged
    file of :class:`hitme.outputs.Outputs`).

    Parameters
    ----------
    path : str or Path
        Output image; the format follows the suffix (png, pdf, svg). Written atomically.
    p0_m, v0_mps : array_like, shape (K, 3)
        The K trajectories to draw (two in the paper).
    theta : float
        θ of the 'optimal' method.
    half_size_m : float
        R of the parallelepipedic method.
    reading : Reading or its value
        The parallelepipedic reading.
    g : float
    dpi : int
    """
    p0, v0 = as_states(p0_m, v0_mps)
    d_opt, _ = decide_optimal(p0, v0, theta, g)
    d_par = decide_parallelepiped(p0, v0, half_size_m, g, reading)
    k = len(p0)
    fig = Figure(figsize=(5.0 * k, 5.0))
    FigureCanvasAgg(fig)
    for i in range(k):
        ax = fig.add_subplot(1, k, i + 1, projection="3d")
        plot_decisions(ax, p0[i], v0[i], d_opt[i], d_par[i], g=g, half_size_m=half_size_m,
                       title=f"trajectory {i + 1}")
    fig.suptitle(f"The parabolic trajectories, the 'optimal' direction (θ = {theta:g} rad) in "
                 f"gold and the parallelepipedic direction (R = {half_size_m:g} m, {reading}) "
                 f"in purple", fontsize=10)
    fig.axes[0].legend(loc="upper left", fontsize=7)
    fmt = fmt or check_figure_path(path, force=True).suffix.lstrip(".").lower()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)

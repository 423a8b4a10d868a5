r"""The comparison of the decision methods (paper §2.3, Tables 1–3).

Draws throws toward the robot (:class:`avoid.trajectories.ThrowDistribution`, seeded), runs
every method on all of them — the 'optimal' method by the paper's gradient descent and by the
exact closest point, and the parallelepipedic method for each R — and reports for each the
mean time per decision and the mean (Table 1), variance (Table 2) and median (Table 3) of
:math:`\vec d\cdot\hat v_{opt}`, with :math:`\hat v_{opt}` the unit velocity at the exact
closest point. Variances are population variances (ddof = 0).

Times are wall-clock (``time.perf_counter``) for the whole batch divided by its size: the
vectorised methods decide all trajectories in one call (best of ``repeats`` calls); the gradient
descent loops over them in Python, as a robot deciding one ball at a time would.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from avoid.decisions.optimal import (
    check_theta,
    closest_point,
    closest_point_gradient_descent,
    optimal_direction,
)
from avoid.decisions.parallelepiped import READINGS, Reading, decide_parallelepiped
from avoid.errors import ParameterError
from avoid.trajectories import ThrowDistribution, draw_throws
from hitme.limits import check_allocation

THROW_BYTES = 1024
"""Peak memory per compared throw, bytes (measured: 0.66 KB from 2e4 to 2.2e5 throws, 0.75
KB per gradient-descent throw; rounded up)."""

PAPER_TABLES = {
    "optimal_gradient_descent": {"time_s": 1e-2, "dot_mean": "cos θ"},
    "parallelepiped_R0.2": {"time_s": 1e-4, "dot_mean": 0.1141, "dot_var": 0.4422,
                            "dot_median": 0.0772},
    "parallelepiped_R0": {"time_s": 1e-4, "dot_mean": 0.2167, "dot_var": 0.3943,
                          "dot_median": 0.1626},
}
"""The paper's Tables 1–3, for side-by-side printing."""


@dataclass(frozen=True)
class CompareConfig:
    """Parameters of :func:`run_comparison`.

    Attributes
    ----------
    trajectories : int
        Number of throws (48020 in the paper).
    seed : int
        Seed of ``numpy.random.default_rng``.
    theta : float
        θ of the 'optimal' method, radians in [0, π/2].
    half_sizes_m : tuple of float
        The parallelepipedic method's R values (R_x = R_y = R_z = R), metres.
    reading : Reading or its value
        The reading of x', y', z' (:data:`avoid.decisions.parallelepiped.READINGS`).
    baseline_trajectories : int or None
        How many of the throws the gradient descent decides (its statistics and time are over
        those); all when None.
    repeats : int
        Timing repeats of each vectorised method (the best is kept).
    distribution : ThrowDistribution
    """

    trajectories: int = 48020
    seed: int = 0
    theta: float = 0.3
    half_sizes_m: tuple[float, ...] = (0.2, 0.0)
    reading: Reading = Reading.CROSS_PLANES
    baseline_trajectories: int | None = None
    repeats: int = 3
    distribution: ThrowDistribution = field(default_factory=ThrowDistribution)

    def __post_init__(self) -> None:
        if int(self.trajectories) < 1:
            raise ParameterError(f"trajectories must be >= 1, got {self.trajectories}")
        check_theta(self.theta)
        if not self.half_sizes_m or any(
            not (math.isfinite(R) and R >= 0) for R in self.half_sizes_m
        ):
            raise ParameterError(f"R values must be finite and >= 0, got {self.half_sizes_m}")
        if self.reading not in READINGS:
            raise ParameterError(
                f"reading must be one of {', '.join(READINGS)}, got {self.reading!r}")
        if self.baseline_trajectories is not None and int(self.baseline_trajectories) < 1:
            raise ParameterError(
                f"baseline_trajectories must be >= 1, got {self.baseline_trajectories}")
        if self.baseline_trajectories is not None and \
                int(self.baseline_trajectories) > int(self.trajectories):
            # The baseline decides a subset of the throws: more than all of them cannot be.
            raise ParameterError(
                f"{self.baseline_trajectories} is more than the {self.trajectories} throws "
                "(--trajectories): the gradient descent decides a subset of them",
                "--baseline-trajectories")
        check_allocation(self.trajectories, THROW_BYTES, "--trajectories", "throws")
        if int(self.repeats) < 1:
            raise ParameterError(f"repeats must be >= 1, got {self.repeats}")


@dataclass(frozen=True)
class MethodStats:
    """One method's row of Tables 1–3.

    Attributes
    ----------
    key : str
        Machine name (JSON key), e.g. ``parallelepiped_R0.2``.
    label : str
        Human name.
    time_s : float
        Mean wall-clock time per decision, seconds.
    dot_mean, dot_var, dot_median : float
        Statistics of d·v̂_opt.
    decisions : int
        Number of trajectories decided.
    """

    key: str
    label: str
    time_s: float
    dot_mean: float
    dot_var: float
    dot_median: float
    decisions: int

    def as_dict(self) -> dict:
        return {"time_s": self.time_s, "dot_mean": self.dot_mean, "dot_var": self.dot_var,
                "dot_median": self.dot_median, "decisions": self.decisions}


@dataclass(frozen=True)
class Comparison:
    """The result of :func:`run_comparison`.

    Attributes
    ----------
    config : CompareConfig
    methods : tuple of MethodStats
        Gradient descent, exact, then one per R.
    p0_m, v0_mps : ndarray, shape (N, 3)
        The drawn states.
    gd_other_minimum : float
        Fraction of the baseline's trajectories where the gradient descent stopped at another
        (local) minimum than the exact closest point (|Δt| > 1 ms).
    boundary_fraction : float
        Fraction of trajectories whose closest point is the current one (t = 0): there
        r_opt is not ⟂ v_opt and d·v̂_opt differs from sin θ (erratum 5).
    """

    config: CompareConfig
    methods: tuple[MethodStats, ...]
    p0_m: NDArray[np.float64]
    v0_mps: NDArray[np.float64]
    gd_other_minimum: float
    boundary_fraction: float

    def method(self, key: str) -> MethodStats:
        """The row named ``key``."""
        for m in self.methods:
            if m.key == key:
                return m
        raise KeyError(key)

    def as_dict(self) -> dict:
        c = self.config
        return {
            "trajectories": c.trajectories, "seed": c.seed, "theta_rad": c.theta,
            "sin_theta": math.sin(c.theta), "reading": c.reading,
            "gd_other_minimum_fraction": self.gd_other_minimum,
            "closest_at_t0_fraction": self.boundary_fraction,
            "distribution": asdict(c.distribution),
            "methods": {m.key: m.as_dict() for m in self.methods},
        }


def _timed(fn: Callable[[], object], repeats: int) -> tuple[object, float]:
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _stats(key: str, label: str, d: NDArray, v_hat: NDArray, seconds: float) -> MethodStats:
    dot = np.einsum("ij,ij->i", d, v_hat)
    n = len(dot)
    return MethodStats(key, label, seconds / n, float(dot.mean()), float(dot.var()),
                       float(np.median(dot)), n)


def parallelepiped_key(half_size_m: float) -> str:
    """JSON key of the parallelepipedic row for R (``parallelepiped_R0.2``, ``..._R0``)."""
    return f"parallelepiped_R{half_size_m:g}"


def run_comparison(config: CompareConfig | None = None) -> Comparison:
    """Run every decision method on the same seeded throws (Tables 1–3).

    Parameters
    ----------
    config : CompareConfig, optional

    Returns
    -------
    Comparison

    Examples
    --------
    >>> res = run_comparison(CompareConfig(trajectories=200, seed=1, theta=0.3))
    >>> [m.key for m in res.methods]
    ['optimal_gradient_descent', 'optimal_exact', 'parallelepiped_R0.2', 'parallelepiped_R0']
    >>> abs(res.method("optimal_exact").dot_mean - math.sin(0.3)) < 1e-9
    True
    """
    c = CompareConfig() if config is None else config
    g = c.distribution.g
    p0, v0 = draw_throws(c.trajectories, np.random.default_rng(c.seed), c.distribution)

    exact, t_exact = _timed(lambda: closest_point(p0, v0, g), c.repeats)
    d_exact, t_dir = _timed(lambda: optimal_direction(exact.r_m, exact.v_mps, c.theta), c.repeats)
    v_hat = exact.v_mps / np.linalg.norm(exact.v_mps, axis=1)[:, None]

    nb = c.trajectories if c.baseline_trajectories is None else int(c.baseline_trajectories)
    t0 = time.perf_counter()
    gd = closest_point_gradient_descent(p0[:nb], v0[:nb], g)
    d_gd = optimal_direction(gd.r_m, gd.v_mps, c.theta)
    t_gd = time.perf_counter() - t0
    other = float(np.mean(np.abs(gd.t_s - exact.t_s[:nb]) > 1e-3))

    rows = [
        _stats("optimal_gradient_descent", "optimal (gradient descent)", d_gd, v_hat[:nb], t_gd),
        _stats("optimal_exact", "optimal (exact cubic)", d_exact, v_hat, t_exact + t_dir),
    ]
    for half in c.half_sizes_m:
        d_par, t_par = _timed(
            lambda half=half: decide_parallelepiped(p0, v0, half, g, c.reading), c.repeats)
        rows.append(_stats(parallelepiped_key(half), f"parallelepipedic R={half:g}", d_par,
                           v_hat, t_par))
    return Comparison(c, tuple(rows), p0, v0, other, float(np.mean(exact.t_s == 0)))


def _fmt(x: object, spec: str) -> str:
    return format(x, spec) if isinstance(x, float | int) else str(x)


def format_tables(result: Comparison) -> str:
    """Tables 1–3 as text, each method beside the paper's value.

    Parameters
    ----------
    result : Comparison

    Returns
    -------
    str
    """
    c = result.config
    head = (f"{c.trajectories} throws toward the robot (seed {c.seed}), θ = {c.theta:g} rad, "
            f"parallelepipedic reading '{c.reading}'")
    width = max(len(m.label) for m in result.methods) + 2
    lines = [head, ""]
    tables = [
        ("Table 1: mean over the trajectories", [("time per decision (s)", "time_s", ".2e"),
                                                 ("d · v_opt", "dot_mean", ".4f")]),
        ("Table 2: variance", [("d · v_opt", "dot_var", ".4f")]),
        ("Table 3: median", [("d · v_opt", "dot_median", ".4f")]),
    ]
    for title, rows in tables:
        lines.append(title)
        lines.append(f"  {'method':<{width}}"
                     + "".join(f"{r[0]:>24}{'paper':>10}" for r in rows))
        for m in result.methods:
            paper = PAPER_TABLES.get(m.key, {})
            cells = "".join(f"{_fmt(getattr(m, attr), spec):>24}"
                            f"{_fmt(paper.get(attr, '-'), spec):>10}" for _, attr, spec in rows)
            lines.append(f"  {m.label:<{width}}{cells}")
        lines.append("")
    gd = result.method("optimal_gradient_descent")
    lines.append(f"sin θ = {math.sin(c.theta):.6f}: the exact mean d · v_opt (Table 1 prints "
                 f"cos θ = {math.cos(c.theta):.6f}, erratum 5); closest point at t = 0 (where "
                 f"d · v_opt != sin θ) on {100 * result.boundary_fraction:.2f}% of trajectories")
    for m in result.methods[1:]:
        lines.append(f"speed-up over the gradient descent, {m.label}: "
                     f"{gd.time_s / m.time_s:.0f}x")
    lines.append(f"gradient descent stopped at another local minimum on "
                 f"{100 * result.gd_other_minimum:.2f}% of {gd.decisions} trajectories")
    return "\n".join(lines)

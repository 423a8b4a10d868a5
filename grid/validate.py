r"""Monte Carlo check of the velocity-error bound (eqs. 10, 12, 13).

Throws start and end at uniformly random points of the L x L grid with flight times spread
around the nominal :math:`\tau`. Each bounce point is perturbed per component and the flight
time by the measurement errors, the velocity is recomputed with eq. 10, and the error
:math:`\|\Delta\vec v\|` is compared with

- eq. 13, the grid's bound at the nominal flight time (the number the design reports);
- eq. 12, each throw's own bound (its own chord and flight time);
- the strict worst-case bound of :func:`grid.design.worst_case_bound`.

Perturbations follow the paper's model (§3.2): the timer measures :math:`\tau` with an
absolute error :math:`\Delta\tau` and the first bounce time is the origin, so the vertical
error is :math:`g\,\delta\tau/2` at every instant of the flight. ``uniform`` draws each error
uniformly within :math:`\pm\Delta x` and :math:`\pm\Delta\tau` (the bound's worst-case box);
``gaussian`` treats :math:`\Delta x` and :math:`\Delta\tau` as one-sigma standard
uncertainties, the reading a metrologist would give them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from grid.design import DesignInputs, grid_terms, worst_case_bound
from hitme.limits import check_allocation

THROW_BYTES = 32
"""Peak memory per Monte Carlo throw, bytes (measured: 24.5 from 1e6 to 5e6 throws)."""


class Noise(StrEnum):
    """Perturbation model of :func:`validate_bound`."""

    UNIFORM = "uniform"
    GAUSSIAN = "gaussian"


@dataclass(frozen=True)
class ValidationResult:
    """Distribution of the velocity error against the bounds.

    Attributes
    ----------
    throws : int
    noise : str
    bound_mps : float
        Eq. 13 at the nominal flight time.
    bound_worst_case_mps : float
        Strict bound at the shortest simulated flight time.
    max_mps, p99_mps, p50_mps, mean_mps : float
        Statistics of :math:`\\|\\Delta\\vec v\\|`.
    share_above_bound : float
        Share of throws above eq. 13.
    share_above_own_bound : float
        Share above each throw's own eq. 12 bound.
    share_above_worst_case : float
        Share above the strict bound evaluated at each throw's own flight time (0 for
        ``uniform`` noise, by construction).
    errors_mps : ndarray, shape (throws,)
        The sampled errors, for plotting.
    """

    throws: int
    noise: str
    bound_mps: float
    bound_worst_case_mps: float
    max_mps: float
    p99_mps: float
    p50_mps: float
    mean_mps: float
    share_above_bound: float
    share_above_own_bound: float
    share_above_worst_case: float
    errors_mps: NDArray[np.float64]

    def summary(self) -> dict:
        """All statistics, without the samples."""
        return {k: v for k, v in self.__dict__.items() if k != "errors_mps"}


def sample_velocity_errors(
    size_m: float,
    position_error_m: float,
    inputs: DesignInputs,
    throws: int,
    rng: np.random.Generator,
    noise: Noise = Noise.UNIFORM,
    flight_time_spread: float = 0.1,
    chunk: int = 250_000,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""Sample throws and their exact eq.-10 velocity errors, vectorised in chunks.

    ``progress`` wraps the loop over the chunks (a progress bar).

    Returns
    -------
    errors : ndarray, shape (throws,)
        :math:`\|\vec v_{est} - \vec v_{true}\|`, m/s (independent of the instant in the flight).
    own_bound : ndarray, shape (throws,)
        Each throw's eq. 12 bound (chord and flight time of its own).
    own_worst : ndarray, shape (throws,)
        Each throw's strict bound (:func:`grid.design.worst_case_bound` at its own tau).
    """
    if throws < 1:
        raise ValueError(f"throws must be >= 1, got {throws}")
    if not 0 <= flight_time_spread < 1:
        raise ValueError(f"flight_time_spread must be in [0, 1), got {flight_time_spread}")
    check_allocation(throws, THROW_BYTES, "--throws", "throws")
    tau0, dtau, g, dx = inputs.flight_time_s, inputs.timing_error_s, inputs.g, position_error_m
    errors = np.empty(throws)
    own_bound = np.empty(throws)
    own_worst = np.empty(throws)
    for start in (progress or iter)(range(0, throws, chunk)):
        m = min(chunk, throws - start)
        x0 = rng.uniform(0.0, size_m, (m, 2))
        x1 = rng.uniform(0.0, size_m, (m, 2))
        tau = tau0 * (1.0 + rng.uniform(-flight_time_spread, flight_time_spread, m))
        if noise is Noise.UNIFORM:
            d0 = rng.uniform(-dx, dx, (m, 2))
            d1 = rng.uniform(-dx, dx, (m, 2))
            dt = rng.uniform(-dtau, dtau, m)
        else:
            d0 = rng.normal(0.0, dx, (m, 2))
            d1 = rng.normal(0.0, dx, (m, 2))
            dt = rng.normal(0.0, dtau, m)
        tau_est = tau + dt
        chord = x1 - x0
        # Eq. 10 with measured and true inputs; the -g t e_z term cancels, leaving g dt / 2.
        dv_h = (chord + d1 - d0) / tau_est[:, None] - chord / tau[:, None]
        dv_z = 0.5 * g * dt
        sl = slice(start, start + m)
        errors[sl] = np.sqrt(np.einsum("ij,ij->i", dv_h, dv_h) + dv_z**2)
        c = np.linalg.norm(chord, axis=1)
        own_bound[sl] = 2.0 * dx / tau + 0.5 * g * dtau + c * dtau / tau**2
        own_worst[sl] = (
            2.0 * np.sqrt(2.0) * dx / (tau - dtau) + 0.5 * g * dtau + c * dtau / (tau * (tau - dtau))
        )
    return errors, own_bound, own_worst


def validate_bound(
    size_m: float,
    cells: float,
    inputs: DesignInputs,
    throws: int = 1_000_000,
    noise: Noise = Noise.UNIFORM,
    seed: int = 0,
    position_error_m: float | None = None,
    flight_time_spread: float = 0.1,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> ValidationResult:
    """Monte Carlo validation of the bound of a grid (``progress`` wraps its chunks).

    Examples
    --------
    >>> r = validate_bound(4.0, 40, DesignInputs(), throws=20_000, seed=1)
    >>> r.share_above_worst_case, bool(r.max_mps < r.bound_worst_case_mps)
    (0.0, True)
    """
    terms = grid_terms(size_m, cells, inputs, position_error_m)
    rng = np.random.default_rng(seed)
    errors, own_bound, own_worst = sample_velocity_errors(
        size_m, terms.position_error_m, inputs, throws, rng, noise, flight_time_spread,
        progress=progress,
    )
    shortest = DesignInputs(
        flight_time_s=inputs.flight_time_s * (1.0 - flight_time_spread),
        timing_error_s=inputs.timing_error_s,
        g=inputs.g,
        throw_speed_mps=inputs.throw_speed_mps,
    )
    return ValidationResult(
        throws=throws,
        noise=noise.value,
        bound_mps=terms.bound_mps,
        bound_worst_case_mps=worst_case_bound(size_m, terms.position_error_m, shortest),
        max_mps=float(errors.max()),
        p99_mps=float(np.quantile(errors, 0.99)),
        p50_mps=float(np.median(errors)),
        mean_mps=float(errors.mean()),
        share_above_bound=float(np.mean(errors > terms.bound_mps)),
        share_above_own_bound=float(np.mean(errors > own_bound)),
        share_above_worst_case=float(np.mean(errors > own_worst)),
        errors_mps=errors,
    )


def plot_validation(ax, result: ValidationResult, bins: int = 200) -> None:
    """Histogram of the sampled errors with the bounds marked, on a matplotlib ``ax``."""
    ax.hist(result.errors_mps, bins=bins, density=True, color="0.6", label="sampled |Δv|")
    ax.axvline(result.bound_mps, color="tab:red", label=f"eq. 13 bound {result.bound_mps:.3f} m/s")
    ax.axvline(result.bound_worst_case_mps, color="tab:purple", linestyle="--",
               label=f"strict bound {result.bound_worst_case_mps:.3f} m/s")
    ax.axvline(result.p99_mps, color="tab:blue", linestyle=":",
               label=f"99th percentile {result.p99_mps:.3f} m/s")
    ax.set_xlabel("velocity error |Δv| (m/s)")
    ax.set_ylabel("density")
    ax.set_title(f"{result.throws:,} simulated throws, {result.noise} perturbations")
    ax.legend(fontsize=8)

r"""The paper's eq. 12 bound per flight, with Δx and Δτ mapped from the bounces' sigmas.

``delta_v_bound_mps`` is eq. 12 as printed (:func:`hitme.ballistics.velocity_error_bound`,
Table 4's Δv column); ``delta_v_bound_strict_mps`` the bound that dominates every error in the
box (:func:`hitme.ballistics.velocity_error_bound_strict`, erratum 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimate.flights import Flight
from hitme.ballistics import (
    G_STANDARD,
    horizontal_chord,
    velocity_error_bound,
    velocity_error_bound_strict,
)
from hitme.limits import CELL_SIDE, check_metres


@dataclass(frozen=True)
class BoundConfig:
    """How the bounces' sigmas become eq. 12's Δx and Δτ.

    By default ``Δx = k_sigma · max(σ_x, σ_y)`` over the flight's two bounces and
    ``Δτ = k_sigma · sqrt(σ_t0² + σ_t1²)`` (the σ of τ = t1 − t0), i.e. a ``k_sigma``-sigma
    half-width. ``cell_m`` replaces Δx with the paper's reading resolution L/n (§3.2), and
    ``dtau_s`` replaces Δτ with the paper's timer error (1/fps).
    """

    k_sigma: float = 2.0
    cell_m: float | None = None
    dtau_s: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.k_sigma) and self.k_sigma > 0):
            raise ValueError(f"k_sigma must be a finite number > 0, got {self.k_sigma!r}")
        for name in ("cell_m", "dtau_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.cell_m is not None:
            check_metres(self.cell_m, "--cell", CELL_SIDE)

    def describe(self) -> str:
        dx = f"L/n = {self.cell_m:g} m" if self.cell_m is not None else \
            f"{self.k_sigma:g} max(sigma_x, sigma_y)"
        dt = f"{self.dtau_s:g} s" if self.dtau_s is not None else \
            f"{self.k_sigma:g} sqrt(sigma_t0^2 + sigma_t1^2)"
        return f"dx = {dx}; dtau = {dt}"


@dataclass(frozen=True)
class FlightBound:
    """Eq. 12 for one flight (m/s), with the Δx, Δτ, τ and horizontal chord it used."""

    dx_m: float
    dtau_s: float
    tau_s: float
    chord_m: float
    eps_position_mps: float
    eps_vertical_mps: float
    eps_horizontal_mps: float
    g: float = G_STANDARD

    @property
    def bound_mps(self) -> float:
        """Eq. 12 as printed: ε_position + ε_vertical + ε_horizontal."""
        return self.eps_position_mps + self.eps_vertical_mps + self.eps_horizontal_mps

    @property
    def bound_strict_mps(self) -> float:
        r"""A bound that dominates every error in the box (erratum 3).

        :math:`2\sqrt2\,\Delta x/(\tau - \Delta\tau) + g\Delta\tau/2
        + \|\vec x_1 - \vec x_0\|\Delta\tau/(\tau(\tau - \Delta\tau))`: the norm of
        eq. 11's position vector, and the exact rather than first-order change of
        :math:`1/\tau` (the same strict bound as ``grid``'s ``bound_worst_case_mps``).
        Infinite when Δτ >= τ.
        """
        return float(velocity_error_bound_strict(self.chord_m, self.tau_s, self.dx_m,
                                                 self.dtau_s, self.g))

    def as_dict(self) -> dict:
        return {**self.__dict__, "bound_mps": self.bound_mps,
                "bound_strict_mps": self.bound_strict_mps}


def flight_bound(flight: Flight, config: BoundConfig, g: float = G_STANDARD) -> FlightBound:
    """The paper's eq. 12 bound for ``flight``.

    Examples
    --------
    The paper's grid (L = 4 m, n = 40, 30 fps) on a 1 s flight along the grid's diagonal:

    >>> from estimate.flights import Flight
    >>> f = Flight(1, 1, 2, 0.0, 1.0, np.zeros(3), np.array([4.0, 4.0, 0.0]),
    ...            np.zeros((6, 6)), (0, 1))
    >>> b = flight_bound(f, BoundConfig(cell_m=0.1, dtau_s=1 / 30))
    >>> round(b.bound_mps, 3), round(b.bound_strict_mps, 3)
    (0.552, 0.651)
    """
    c = flight.covariance
    s = np.sqrt(np.clip(np.diag(c), 0.0, None))
    dx = config.cell_m if config.cell_m is not None else config.k_sigma * max(s[[1, 2, 4, 5]])
    dtau = config.dtau_s if config.dtau_s is not None else config.k_sigma * flight.sigma_tau_s
    chord = float(horizontal_chord(flight.x0_m, flight.x1_m))
    e_pos, e_vert, e_hor = velocity_error_bound(chord, flight.tau_s, dx, dtau, g)
    return FlightBound(float(dx), float(dtau), flight.tau_s, chord, float(e_pos),
                       float(e_vert), float(e_hor), g)

"""Which flight each sample time falls in, and the times of a fixed-rate truth."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimate.errors import SamplesError
from estimate.flights import Flight
from hitme.limits import check_allocation

SAMPLE_BYTES = 1024
"""Peak memory per truth sample, bytes (measured: 0.76 KB at 680 000 samples, rounded up)."""


def rate_times(flights: tuple[Flight, ...], rate_hz: float) -> NDArray[np.float64]:
    """Times ``k / rate_hz`` (a fixed clock) spanning all flights.

    Raises :class:`hitme.errors.InputError` (naming ``--rate``) before allocating when the
    samples' arrays would not fit in memory (:func:`hitme.limits.check_allocation`).

    Examples
    --------
    >>> from estimate.flights import Flight
    >>> f = Flight(1, 1, 2, 0.0, 0.1, np.zeros(3), np.ones(3) * [1, 0, 0],
    ...            np.zeros((6, 6)), (0, 1))
    >>> rate_times((f,), 50).round(3).tolist()
    [0.0, 0.02, 0.04, 0.06, 0.08, 0.1]
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be a finite number > 0, got {rate_hz!r}")
    t0 = min(f.t0_s for f in flights)
    t1 = max(f.t1_s for f in flights)
    k0, k1 = math.ceil(t0 * rate_hz - 1e-9), math.floor(t1 * rate_hz + 1e-9)
    check_allocation(k1 - k0 + 1, SAMPLE_BYTES, "--rate", "truth samples")
    return np.arange(k0, k1 + 1) / rate_hz


def assign_flights(flights: tuple[Flight, ...], t_truth: ArrayLike) -> NDArray[np.int64]:
    """Index of the flight containing each truth time, -1 outside every flight.

    A time on a bounce shared by two flights goes to the later flight.

    Examples
    --------
    >>> from estimate.flights import Flight
    >>> f = [Flight(1, b, b + 1, t0, t1, np.zeros(3), np.array([1.0, 0, 0]),
    ...             np.zeros((6, 6)), (b, b + 1)) for b, (t0, t1) in enumerate([(0, 1), (1, 1.5)])]
    >>> assign_flights(tuple(f), [-0.1, 0.0, 0.5, 1.0, 1.5, 1.6]).tolist()
    [-1, 0, 0, 1, 1, -1]
    """
    t = np.asarray(t_truth, dtype=np.float64)
    t0 = np.array([f.t0_s for f in flights])
    t1 = np.array([f.t1_s for f in flights])
    i = np.searchsorted(t0, t, side="right") - 1
    inside = (i >= 0) & (t <= t1[np.clip(i, 0, None)])
    return np.where(inside, i, -1)


def flight_arrays(flights: tuple[Flight, ...]) -> tuple[NDArray, NDArray, NDArray]:
    """The flights' parameters ``(t0, x0, y0, t1, x1, y1)`` (F, 6), end heights (F, 2) and the
    indices of their parameters in the bounce table's parameter vector (F, 6)."""
    params = np.array([[f.t0_s, f.x0_m[0], f.x0_m[1], f.t1_s, f.x1_m[0], f.x1_m[1]]
                       for f in flights])
    z = np.array([[f.x0_m[2], f.x1_m[2]] for f in flights])
    index = np.stack([f.param_index for f in flights])
    return params, z, index


def sample_times(t_s: ArrayLike, name: str = "sample times") -> NDArray[np.float64]:
    """Times as a finite (N,) float array; :class:`SamplesError` naming the first bad one."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"{name} must have shape (N,), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise SamplesError(f"{name} contain NaN or infinite values "
                           f"(first at index {int(np.flatnonzero(~np.isfinite(t))[0])})")
    return t

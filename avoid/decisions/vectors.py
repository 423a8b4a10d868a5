"""Unit vectors row by row, for the decision methods' directions."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def unit_rows(x: NDArray) -> tuple[NDArray, NDArray]:
    """Each row of ``x`` ``(N, 3)`` over its length, and the lengths ``(N,)``; zero rows stay
    zero.

    Scaled by the row's largest component first: components of 1e-161 (a crossing 1e80 m
    out) square into subnormals, whose plain norm is off by a part in 500, or 0.

    Examples
    --------
    >>> u, n = unit_rows(np.array([[1e-161, 1e-161, 0.0], [0.0, 0.0, 0.0]]))
    >>> round(float(np.linalg.norm(u[0])), 12), u[1].tolist(), bool(n[0] > 0)
    (1.0, [0.0, 0.0, 0.0], True)
    """
    x = np.asarray(x, dtype=np.float64)
    top = np.max(np.abs(x), axis=1)
    scaled = x / np.where(top > 0, top, 1.0)[:, None]
    n = np.linalg.norm(scaled, axis=1)
    return scaled / np.where(n > 0, n, 1.0)[:, None], n * top

"""The image of a sphere through a lens, from rays of its tangent cone (erratum 19).

:meth:`hitme.camera.CameraModel.sphere_image` projects ``RIM_POINTS`` rays of the cone of
rays tangent to the ball (:func:`rim_rays`) through the camera's full lens model; the
outline's centre is their polygon's area centroid (:func:`polygon_centroid`, extrapolated:
:func:`rim_image`) and its radius the smaller semi-axis (:func:`semi_axis`). The derivatives
by the ball's centre go through the rays' own (:func:`rim_rays_jacobian`) and the lens's,
linearised (:func:`linearised_difference`). Pure numpy; the lens is the caller's.
"""

# Geometry keeps its symbols (Xc: centres in the camera frame), as camera.py does.
# ruff: noqa: N803

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

RIM_POINTS = 12
"""Rays of a sphere's tangent cone projected for its image (:meth:`CameraModel.sphere_image`):
a multiple of 4, for the four principal rims, and even, for the polygon of every other one.
With 12 the extrapolated centroid is within 0.002 px of the exact outline's through the action
camera's lens, at the image corners too (16: 0.0007 px; 8: 0.018 px)."""


def polygon_centroid(poly: ArrayLike) -> NDArray[np.float64]:
    """Area centroid of simple polygons, vertices ``(n, 2)`` or ``(n, M, 2)`` (M polygons),
    by the shoelace formula.

    Examples
    --------
    >>> polygon_centroid(np.array([[0, 0], [2, 0], [2, 2], [0, 2.0]])).tolist()
    [1.0, 1.0]
    """
    p = np.asarray(poly, dtype=np.float64)
    # About the vertices' mean: far from the origin the shoelace's products cancel.
    mean = p.mean(axis=0)
    p = p - mean
    x, y = p[..., 0], p[..., 1]
    xn, yn = np.roll(x, -1, axis=0), np.roll(y, -1, axis=0)
    cross = x * yn - xn * y
    area = cross.sum(axis=0) / 2
    return mean + np.stack([((x + xn) * cross).sum(axis=0), ((y + yn) * cross).sum(axis=0)],
                           axis=-1) / (6 * area[..., None])


def radial_basis(Xc: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The direction ``(M, 3)`` of the radial plane (through the optical axis and the centre's
    ray) for camera-frame centres ``Xc`` ``(M, 3)``, ``(x, y, 0) / |(x, y)|``, and its
    derivative ``(M, 3, 3)`` by the centre; on the optical axis (within 1e-9 of it), where
    the plane is undefined and the outline round, ``(1, 0, 0)`` and 0."""
    d = np.linalg.norm(Xc, axis=1)
    rho = np.hypot(Xc[:, 0], Xc[:, 1])
    off = rho > 1e-9 * d
    inv = np.where(off, 1.0 / np.maximum(rho, 1e-300), 0.0)
    basis = np.column_stack([Xc[:, 0] * inv, Xc[:, 1] * inv, np.zeros(len(Xc))])
    basis[~off] = [1.0, 0.0, 0.0]
    b2 = basis[:, :2]
    db = np.zeros((len(Xc), 3, 3))
    db[:, :2, :2] = (np.eye(2) - b2[:, :, None] * b2[:, None, :]) * inv[:, None, None]
    return basis, db


def rim_rays(Xc: NDArray[np.float64], radius_m: float,
              basis: NDArray[np.float64] | None = None,
              count: int = RIM_POINTS) -> NDArray[np.float64]:
    """``count`` rays ``(count, M, 3)`` of the tangent cones of spheres at camera-frame
    centres ``Xc`` ``(M, 3)``, the first in the radial plane (the one through the optical axis
    and the centre's ray), then around the cone at equal angles (4: the principal rims).

    ``basis`` ``(M, 3)``: start the rays in the plane of the centre's ray and this direction
    instead (made perpendicular to the ray). Differences of the rays by the centre hold it
    fixed: the radial plane turns abruptly about the optical axis, the outline does not.
    """
    d = np.linalg.norm(Xc, axis=1, keepdims=True)
    axis = Xc / d
    if basis is None:
        basis = radial_basis(Xc)[0]
    radial = basis - np.sum(basis * axis, axis=1, keepdims=True) * axis
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    across = np.cross(axis, radial)
    sin_a = np.clip(radius_m / d, 0.0, 0.999)
    cos_a = np.sqrt(1.0 - sin_a**2)
    phi = 2.0 * np.pi * np.arange(count) / count
    return cos_a * axis + sin_a * (np.cos(phi)[:, None, None] * radial
                                   + np.sin(phi)[:, None, None] * across)


def rim_rays_jacobian(Xc: NDArray[np.float64], radius_m: float,
                       basis: NDArray[np.float64] | None = None,
                       count: int = RIM_POINTS) -> NDArray[np.float64]:
    """The derivatives ``(count, M, 3, 3)`` of :func:`rim_rays` by the centres ``Xc``,
    with ``basis`` held fixed, or (None) with the radial plane turning as the centre moves.

    With ``a = X / d``, ``s = R / d``, ``c = sqrt(1 - s^2)``, the radial direction ``r`` the
    basis ``b`` made perpendicular to ``a`` and ``t = a x r``, a ray is
    ``c a + s (cos(phi) r + sin(phi) t)``; ``da = (I - a a^T) / d``, ``ds = -(s / d) a^T``,
    ``dc = -(s / c) ds``, ``dr = (I - r r^T) du / |u|`` for ``u = b - (b.a) a`` (turning,
    ``b`` and ``db`` from :func:`radial_basis`), and ``dt = da x r + a x dr`` column by
    column.
    """
    d = np.linalg.norm(Xc, axis=1)
    a = Xc / d[:, None]
    eye = np.eye(3)
    da = (eye - a[:, :, None] * a[:, None, :]) / d[:, None, None]
    sin_a = np.clip(radius_m / d, 0.0, 0.999)
    cos_a = np.sqrt(1.0 - sin_a**2)
    ds = -(sin_a / d)[:, None] * a
    dc = -(sin_a / cos_a)[:, None] * ds
    if basis is None:
        basis, db = radial_basis(Xc)
    else:
        db = np.zeros((len(Xc), 3, 3))
    ba = np.sum(basis * a, axis=1)
    u = basis - ba[:, None] * a
    un = np.linalg.norm(u, axis=1)
    r = u / un[:, None]
    du = (db - a[:, :, None] * (np.einsum("mi,mij->mj", basis, da)
                                + np.einsum("mi,mij->mj", a, db))[:, None, :]
          - ba[:, None, None] * da)
    dr = np.einsum("mij,mjk->mik", eye - r[:, :, None] * r[:, None, :], du) / un[:, None, None]
    t = np.cross(a, r)
    dt = (np.cross(da.transpose(0, 2, 1), r[:, None, :])
          + np.cross(a[:, None, :], dr.transpose(0, 2, 1))).transpose(0, 2, 1)
    phi = 2.0 * np.pi * np.arange(count) / count
    cphi, sphi = np.cos(phi)[:, None, None, None], np.sin(phi)[:, None, None, None]
    ring = cphi * r[None, :, :, None] + sphi * t[None, :, :, None]
    return (a[None, :, :, None] * dc[None, :, None, :] + cos_a[None, :, None, None] * da[None]
            + ring * ds[None, :, None, :]
            + sin_a[None, :, None, None] * (cphi * dr[None] + sphi * dt[None]))


def linearised_difference(fn, px: NDArray[np.float64], dpx: NDArray[np.float64],
                           h: float = 1e-4) -> NDArray[np.float64]:
    """The derivatives ``(M, ..., 3)`` by the centres of ``fn`` of the pixels ``px``
    ``(N, M, 2)`` (``fn``: ``(N, K, 2)`` to ``(K, ...)``), through their linearisation ``dpx``
    ``(N, M, 2, 3)``: central differences of ``h`` (m) along each axis, the six evaluations
    in one call."""
    n, m = px.shape[:2]
    shifted = px[:, None, None] + h * np.einsum("s,nmia->nsami", np.array([1.0, -1.0]), dpx)
    out = fn(shifted.reshape(n, 6 * m, 2))
    out = out.reshape(2, 3, m, *out.shape[1:])
    return np.moveaxis((out[0] - out[1]) / (2 * h), 0, -1)


def rim_image(px: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The outline's centre ``(M, 2)`` and smaller semi-axis ``(M,)`` from the images ``px``
    ``(RIM_POINTS, M, 2)`` of :func:`rim_rays`.

    The centre is the area centroid of their polygon, extrapolated from it and the polygon of
    every other point (an inscribed polygon's centroid converges as the square of the
    spacing: Richardson's ``(4 c_N - c_{N/2}) / 3``); the semi-axis the shorter half of the
    distances between the two rims in the radial plane and the two across it (a wide lens
    squeezes the radial direction: there the blob may be its narrowest).
    """
    centre = (4.0 * polygon_centroid(px) - polygon_centroid(px[::2])) / 3.0
    return centre, semi_axis(px[:: RIM_POINTS // 4])


def semi_axis(rims: NDArray[np.float64]) -> NDArray[np.float64]:
    """The shorter half ``(M,)`` of the distances between the images ``rims`` ``(4, M, 2)``
    of the two principal rims in the radial plane (0, 2) and of the two across it (1, 3)."""
    return 0.5 * np.minimum(np.linalg.norm(rims[0] - rims[2], axis=1),
                            np.linalg.norm(rims[1] - rims[3], axis=1))

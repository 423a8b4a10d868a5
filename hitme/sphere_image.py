"""The image of a sphere through a lens, from rays of its tangent cone (erratum 19).

:meth:`hitme.camera.CameraModel.sphere_image` projects ``RIM_POINTS`` rays of the cone of
rays tangent to the ball (:func:`rim_rays`) through the camera's full lens model; the
outline's centre is their polygon's area centroid (:func:`polygon_centroid`, extrapolated:
:func:`rim_image`) and its radius the smaller semi-axis (:func:`semi_axis`). The derivatives
by the ball's centre go through the rays' own (:func:`rim_rays_with_jacobians`) and the lens's,
chained (:func:`rim_image_jacobian`). Pure numpy; the lens is the caller's.
"""

# Geometry keeps its symbols (Xc: centres in the camera frame), as camera.py does.
# ruff: noqa: N803

from __future__ import annotations

from dataclasses import dataclass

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
    xn, yn = _following(x), _following(y)
    cross = x * yn - xn * y
    area = cross.sum(axis=0) / 2
    return mean + np.stack([((x + xn) * cross).sum(axis=0), ((y + yn) * cross).sum(axis=0)],
                           axis=-1) / (6 * area[..., None])


def _following(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each polygon vertex's successor (axis 0, cyclic): ``np.roll(v, -1, axis=0)``."""
    return np.concatenate([v[1:], v[:1]])


def radial_basis(Xc: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The direction ``(M, 3)`` of the radial plane (through the optical axis and the centre's
    ray) for camera-frame centres ``Xc`` ``(M, 3)``, ``(x, y, 0) / |(x, y)|``, and its
    derivative ``(M, 3, 3)`` by the centre; on the optical axis (within 1e-9 of it), where
    the plane is undefined and the outline round, ``(1, 0, 0)`` and 0."""
    d = _norm(Xc)
    rho = np.hypot(Xc[:, 0], Xc[:, 1])
    off = rho > 1e-9 * d
    inv = np.where(off, 1.0 / np.maximum(rho, 1e-300), 0.0)
    basis = np.column_stack([Xc[:, 0] * inv, Xc[:, 1] * inv, np.zeros(len(Xc))])
    basis[~off] = [1.0, 0.0, 0.0]
    b2 = basis[:, :2]
    db = np.zeros((len(Xc), 3, 3))
    db[:, :2, :2] = (np.eye(2) - b2[:, :, None] * b2[:, None, :]) * inv[:, None, None]
    return basis, db


@dataclass(frozen=True)
class _Cone:
    """The cone of rays tangent to spheres at camera-frame centres (M of them): their
    distance ``d`` and direction ``a``, the sine and cosine of the half-angle, the radial
    plane's direction ``b`` and its derivative ``db`` (:func:`radial_basis`), ``b`` made
    perpendicular to ``a`` (``u = b - ba a``, length ``un``) as the unit ``r``, and
    ``t = a x r``."""

    d: NDArray[np.float64]
    a: NDArray[np.float64]
    sin_a: NDArray[np.float64]
    cos_a: NDArray[np.float64]
    b: NDArray[np.float64]
    db: NDArray[np.float64]
    ba: NDArray[np.float64]
    un: NDArray[np.float64]
    r: NDArray[np.float64]
    t: NDArray[np.float64]

    def rays(self, count: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``count`` rays ``(count, M, 3)``, the first in the radial plane, then around the
        cone at equal angles, and the unit ring they are on, ``cos(phi) r + sin(phi) t``."""
        cphi, sphi = _ring_angles(count)
        ring = cphi[:, None, None] * self.r + sphi[:, None, None] * self.t
        return self.cos_a[:, None] * self.a + self.sin_a[:, None] * ring, ring


def _ring_angles(count: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cosine and sine (count,) of ``count`` angles equally spaced around the cone from 0,
    the radial plane: where :meth:`_Cone.rays` starts its rays."""
    phi = 2.0 * np.pi * np.arange(count) / count
    return np.cos(phi), np.sin(phi)


def _cone(Xc: NDArray[np.float64], radius_m: float) -> _Cone:
    """:class:`_Cone` of spheres of ``radius_m`` at camera-frame centres ``Xc`` ``(M, 3)``."""
    d = _norm(Xc)
    a = Xc / d[:, None]
    sin_a = np.clip(radius_m / d, 0.0, 0.999)
    b, db = radial_basis(Xc)
    ba = np.sum(b * a, axis=1)
    u = b - ba[:, None] * a
    un = _norm(u)
    r = u / un[:, None]
    return _Cone(d, a, sin_a, np.sqrt(1.0 - sin_a**2), b, db, ba, un, r, _cross(a, r))


def rim_rays(Xc: NDArray[np.float64], radius_m: float,
             count: int = RIM_POINTS) -> NDArray[np.float64]:
    """``count`` rays ``(count, M, 3)`` of the tangent cones of spheres at camera-frame
    centres ``Xc`` ``(M, 3)``, the first in the radial plane (the one through the optical axis
    and the centre's ray), then around the cone at equal angles (4: the principal rims)."""
    return _cone(Xc, radius_m).rays(count)[0]


def rim_rays_with_jacobians(Xc: NDArray[np.float64], radius_m: float,
                            ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                       NDArray[np.float64]]:
    """:func:`rim_rays` ``(RIM_POINTS, M, 3)`` of spheres at camera-frame centres ``Xc``
    ``(M, 3)``, their derivatives by the centres ``(RIM_POINTS, M, 3, 3)`` with the radial
    plane held fixed, and those of the four principal rims ``(4, M, 3, 3)`` with the plane
    turning as the centre moves. The centroid does not depend on where around the cone the
    rays start, and the plane turns abruptly about the optical axis, so the centroid's
    derivatives hold it fixed; the semi-axes are measured in it, so theirs let it turn.

    With ``a = X / d``, ``s = R / d``, ``c = sqrt(1 - s^2)``, the radial direction ``r`` the
    basis ``b`` (:func:`radial_basis`) made perpendicular to ``a``, ``u = b - (b.a) a``, and
    ``t = a x r``, a ray is ``c a + s (cos(phi) r + sin(phi) t)``; ``da = (I - a a^T) / d``,
    ``ds = -(s / d) a^T``, ``dc = -(s / c) ds``, ``dr = (I - r r^T) du / |u|`` with
    ``du = -a (b^T da) - (b.a) da`` (fixed) plus ``(I - a a^T) db`` (turning), and
    ``dt = da x r + a x dr`` column by column.
    """
    k = _cone(Xc, radius_m)
    a, r = k.a, k.r
    da = (np.eye(3) - a[:, :, None] * a[:, None, :]) / k.d[:, None, None]
    ds = -(k.sin_a / k.d)[:, None] * a
    dc = -(k.sin_a / k.cos_a)[:, None] * ds
    du = -a[:, :, None] * (k.b[:, None, :] @ da) - k.ba[:, None, None] * da
    turn = k.db - a[:, :, None] * (a[:, None, :] @ k.db)
    project = (np.eye(3) - r[:, :, None] * r[:, None, :]) / k.un[:, None, None]
    dr = project @ du
    dr_turn = dr + project @ turn
    dt = _cross(da, r[:, :, None]) + _cross(a[:, :, None], dr)
    dt_turn = dt + _cross(a[:, :, None], dr_turn - dr)
    rays, ring = k.rays(RIM_POINTS)
    cphi, sphi = (v[:, None, None, None] for v in _ring_angles(RIM_POINTS))
    common = (a[:, :, None] * dc[:, None, :] + k.cos_a[:, None, None] * da
              + ring[..., None] * ds[:, None, :])
    s4 = k.sin_a[:, None, None]
    fixed = common + s4 * (cphi * dr + sphi * dt)
    q = RIM_POINTS // 4
    turning = common[::q] + s4 * (cphi[::q] * dr_turn + sphi[::q] * dt_turn)
    return rays, fixed, turning


def _norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Lengths (M,) of vectors (M, k)."""
    return np.sqrt(np.einsum("mi,mi->m", v, v))


def _cross(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross products of vectors along axis 1 (broadcast over the other axes): np.cross's
    axis handling costs more than its arithmetic on these small arrays."""
    return np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
                     u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                     u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=1)


def polygon_centroid_jacobian(poly: NDArray[np.float64],
                              dpoly: NDArray[np.float64]) -> NDArray[np.float64]:
    """The derivatives ``(M, 2, P)`` of :func:`polygon_centroid` of polygons ``poly``
    ``(n, M, 2)`` whose vertices move by ``dpoly`` ``(n, M, 2, P)``.

    With the shoelace's ``c_i = x_i y_{i+1} - x_{i+1} y_i``, area ``A = sum(c_i) / 2`` and
    ``S = sum((p_i + p_{i+1}) c_i)``, the centroid is ``C = S / (6 A)``, so
    ``dC = (dS - 6 C dA) / (6 A)``, ``dS = sum((dp_i + dp_{i+1}) c_i + (p_i + p_{i+1}) dc_i)``.
    """
    p = poly - poly.mean(axis=0)
    x, y = p[..., 0], p[..., 1]
    xn, yn = _following(x), _following(y)
    dx, dy = dpoly[..., 0, :], dpoly[..., 1, :]
    dxn, dyn = _following(dx), _following(dy)
    c = x * yn - xn * y
    dc = dx * yn[..., None] + x[..., None] * dyn - dxn * y[..., None] - xn[..., None] * dy
    area = c.sum(axis=0) / 2
    d_area = dc.sum(axis=0) / 2
    s = np.stack([((x + xn) * c).sum(axis=0), ((y + yn) * c).sum(axis=0)], axis=-1)
    ds = np.stack([((dx + dxn) * c[..., None] + (x + xn)[..., None] * dc).sum(axis=0),
                   ((dy + dyn) * c[..., None] + (y + yn)[..., None] * dc).sum(axis=0)], axis=1)
    centre = s / (6 * area[:, None])
    return (ds - 6 * centre[:, :, None] * d_area[:, None, :]) / (6 * area[:, None, None])


def rim_image_jacobian(px: NDArray[np.float64], dpx: NDArray[np.float64],
                       dpx_turning: NDArray[np.float64],
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The derivatives of :func:`rim_image`: of the centre ``(M, 2, P)`` from the pixels'
    ``dpx`` ``(RIM_POINTS, M, 2, P)`` (the rays started in a fixed plane), of the semi-axis
    ``(M, P)`` from the four principal rims' ``dpx_turning`` ``(4, M, 2, P)`` (their plane
    turning with the centre)."""
    duv = (4.0 * polygon_centroid_jacobian(px, dpx)
           - polygon_centroid_jacobian(px[::2], dpx[::2])) / 3.0
    rims = px[:: RIM_POINTS // 4]
    pairs = [(rims[0] - rims[2], dpx_turning[0] - dpx_turning[2]),
             (rims[1] - rims[3], dpx_turning[1] - dpx_turning[3])]
    length = [_norm(v) for v, _ in pairs]
    # d|v| = v^T dv / |v|, of the shorter pair (semi_axis); where they tie (a round outline,
    # on the optical axis) the minimum has a kink, and its mean slope is taken, as central
    # differences give.
    dlen = [(v[:, None, :] @ dv)[:, 0] / n[:, None]
            for (v, dv), n in zip(pairs, length, strict=True)]
    tie = np.abs(length[0] - length[1]) <= 1e-9 * length[0]
    shorter = np.where((length[0] < length[1])[:, None], dlen[0], dlen[1])
    return duv, 0.5 * np.where(tie[:, None], 0.5 * (dlen[0] + dlen[1]), shorter)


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
    return 0.5 * np.minimum(_norm(rims[0] - rims[2]), _norm(rims[1] - rims[3]))

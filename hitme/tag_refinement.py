"""Sub-pixel tag corners from straight-line fits to the four outer edges of the black border.

:func:`refine_corners` replaces a detector's corners (:mod:`hitme.tags`, grid.json order (docs/formats.md) TL,
TR, BR, BL, OpenCV's pixel convention) by the intersections of edge lines:

1. along the middle 76 % of each side, the grey level is sampled (bilinear) across the edge
   over +-0.45 bit (1.5 to 4 px) in steps of 0.25 px (:func:`_edge_points`);
2. the edge point of each profile is the centroid of its positive gradient (dark inside,
   bright outside), which is unbiased for any symmetric blur;
3. a total-least-squares line is fitted per side (:func:`_fit_side_lines`), and the corners are
   the intersections of neighbouring lines (:func:`_intersect_sides`).

Two passes, the second centred on the first's lines. Lens distortion bends edges; sampling the
middle of each side keeps that small for tags that are small in the image.

Corner accuracy
---------------
On blurred, noisy, perspective renders of tags 35-110 px wide the median corner error drops
from 0.06 px (apriltag with ``refine_edges``; 0.12 px without) and 0.34 px (aruco's sub-pixel
refinement) to 0.02 px for both back ends (``tests/test_tags.py``, docs/grid-render.md).
Without ``refine_edges`` the C library's corners are quantised to pixel edges (up to 0.5 px
off on rasterised pages); with it they are sub-pixel (within about 0.2 px), but on the small
tags of ``realdata/apriltag`` it decodes 2 tags fewer (44 vs 46 of 47). The line fit makes
either choice 0.02 px accurate.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.gridfile import get_family

_PROFILE_STEP_PX = 0.25
"""Spacing of the grey-level samples across an edge."""

_MAX_SAMPLES = 64
"""Most profiles per side (one per 1.5 px of side, at least 8)."""

MAX_MOVE_BITS = 1.0
"""How far a refined corner may lie from the detector's, in bits of the tag's shortest side
(half a bit of its mean side, if that is more): the border is one bit wide
and its outer edge the only dark-to-bright edge within a bit of it, so a fit within a bit has
found that edge. (Half a bit kept the detector's own corners of tags 14 px wide, where
pupil-apriltags' decimated quads are often a pixel, 0.6 bit, off: edge tags a millimetre or
more off on 320x240 footage, and a false χ² alarm of a badly laid grid.)"""

# The profile index along a side, shared by every call (the samples beyond a side's own count
# are masked), so that a pass allocates no index array of its own.
_SAMPLE_INDEX = np.arange(_MAX_SAMPLES)


@dataclass(frozen=True)
class _Profiles:
    """Where each tag's profiles are sampled across an edge, px along the outward normal.

    Tags differ in their profile half-length r, so every profile has the longest one's steps,
    the extra ones masked.

    Attributes
    ----------
    offset_px : ndarray, shape (N, S)
        Sample positions ``-r + 0.25 k``.
    mid_px : ndarray, shape (N, S - 1)
        Positions of the differences between neighbouring samples.
    diff_ok : ndarray of bool, shape (N, S - 1)
        Differences inside the tag's own profile.
    """

    offset_px: NDArray[np.float64]
    mid_px: NDArray[np.float64]
    diff_ok: NDArray[np.bool_]


def _profiles(bit_px: NDArray[np.float64]) -> _Profiles:
    """The profiles of tags whose bits are ``bit_px`` (N,) wide: +-r, r = 0.45 bit in [1.5, 4]."""
    r = np.clip(0.45 * bit_px, 1.5, 4.0)
    n_steps = np.floor(2 * r / _PROFILE_STEP_PX + 1e-9).astype(int) + 1
    k_steps = np.arange(n_steps.max())
    s = -r[:, None] + _PROFILE_STEP_PX * k_steps[None, :]             # (N, S)
    step_ok = k_steps[None, :] < n_steps[:, None]
    return _Profiles(s, s[:, :-1] + 0.5 * _PROFILE_STEP_PX, step_ok[:, 1:])


def _edge_points(
    img: NDArray[np.float32], corners_px: NDArray[np.float64], prof: _Profiles
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """The edge point of every profile across the four sides of each tag.

    Parameters
    ----------
    img : ndarray of float32, shape (H, W)
    corners_px : ndarray, shape (N, 4, 2)
        The current corners; side i runs from corner i to corner i + 1.
    prof : _Profiles

    Returns
    -------
    points_px : ndarray, shape (N, 4, T, 2)
        The gradient centroid of each profile, T = 64 profiles per side (the unused masked).
    ok : ndarray of bool, shape (N, 4, T)
        Profiles that exist and have a gradient.
    usable : ndarray of bool, shape (N,)
        Tags whose sides are all at least 4 px long and have at least 4 edge points.
    """
    a, b = corners_px, np.roll(corners_px, -1, axis=1)                # (N, 4, 2) side ends
    length = np.linalg.norm(b - a, axis=2)
    d = (b - a) / np.maximum(length, 1e-9)[..., None]
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1)                     # outward (y down)
    n_samples = np.clip(length / 1.5, 8, _MAX_SAMPLES).astype(int)    # per side, as linspace
    frac = 0.12 + 0.76 * _SAMPLE_INDEX / np.maximum(n_samples[..., None] - 1, 1)
    sample_ok = _SAMPLE_INDEX < n_samples[..., None]                   # (N, 4, T)
    base = a[:, :, None, :] + (frac * length[..., None])[..., None] * d[:, :, None, :]
    pts = (base[:, :, :, None, :]
           + prof.offset_px[:, None, None, :, None] * n[:, :, None, None, :]).astype(np.float32)
    # One map row per side (OpenCV's maps must have fewer than 32767 rows and columns:
    # N * 4 sides, 64 * S samples).
    flat = pts.reshape(len(corners_px) * 4, -1, 2)
    profile = cv2.remap(img, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE).reshape(pts.shape[:-1])
    # In float64: the sums below must not depend on how long the other tags' profiles are.
    g = np.clip(np.diff(profile.astype(np.float64), axis=-1), 0, None)  # dark in, bright out
    g *= prof.diff_ok[:, None, None, :]
    weight = g.sum(axis=-1)
    ok = (weight > 1e-3) & sample_ok
    offset = (g * prof.mid_px[:, None, None, :]).sum(axis=-1) / np.where(ok, weight, 1.0)
    usable = (length >= 4).all(axis=1) & (ok.sum(axis=2) >= 4).all(axis=1)
    return base + offset[..., None] * n[:, :, None, :], ok, usable


def _fit_side_lines(
    points_px: NDArray[np.float64], ok: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Total-least-squares line ``normal . x = dist`` per side: the edge points' principal axis.

    Parameters
    ----------
    points_px : ndarray, shape (N, 4, T, 2)
    ok : ndarray of bool, shape (N, 4, T)
        The points that count.

    Returns
    -------
    normal : ndarray, shape (N, 4, 2)
        Unit normals.
    dist : ndarray, shape (N, 4)
    """
    w = ok.astype(np.float64)
    cnt = np.maximum(w.sum(axis=2), 1.0)
    mean = (w[..., None] * points_px).sum(axis=2) / cnt[..., None]
    q = (points_px - mean[:, :, None, :]) * w[..., None]
    sxx = (q[..., 0] ** 2).sum(axis=2)
    syy = (q[..., 1] ** 2).sum(axis=2)
    sxy = (q[..., 0] * q[..., 1]).sum(axis=2)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
    return normal, (normal * mean).sum(axis=-1)


def _intersect_sides(
    normal: NDArray[np.float64], dist: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Corner i where the line of side i - 1 meets that of side i (Cramer's rule).

    Returns
    -------
    corners_px : ndarray, shape (N, 4, 2)
        Meaningless for a tag whose neighbouring sides are (nearly) parallel.
    meets : ndarray of bool, shape (N,)
        Tags whose neighbouring sides all intersect.
    """
    n1, d1 = np.roll(normal, 1, axis=1), np.roll(dist, 1, axis=1)
    det = n1[..., 0] * normal[..., 1] - n1[..., 1] * normal[..., 0]
    parallel = np.abs(det) < 1e-6
    det = np.where(parallel, 1.0, det)
    corners = np.stack([(d1 * normal[..., 1] - n1[..., 1] * dist) / det,
                        (n1[..., 0] * dist - d1 * normal[..., 0]) / det], axis=-1)
    return corners, ~parallel.any(axis=1)


def refine_corners(
    gray: NDArray[np.uint8], corners_px: ArrayLike, family: str, iterations: int = 2
) -> NDArray[np.float64]:
    """Sub-pixel corners from straight-line fits to the four outer edges of the black border.

    The method is the module docstring's; each pass is :func:`_edge_points`,
    :func:`_fit_side_lines`, :func:`_intersect_sides`.

    Parameters
    ----------
    gray : ndarray of uint8 or float32, shape (H, W)
    corners_px : array_like, shape (4, 2) or (N, 4, 2)
        A detector's corners, grid.json order (docs/formats.md) (TL, TR, BR, BL: clockwise on screen); several
        tags of one image are refined together (one image sampling for all their sides).
    family : str
    iterations : int
        Passes, each centred on the previous one's lines.

    Returns
    -------
    ndarray, the shape of ``corners_px``
        Refined corners; a tag's input unchanged where its fit is degenerate or moves a
        corner by more than :data:`MAX_MOVE_BITS` bit of its shortest side or half a bit
        of the mean side, whichever is larger (1 px at least).
    """
    start = np.asarray(corners_px, dtype=np.float64)
    single = start.shape == (4, 2)
    if single:
        start = start[None]
    if start.ndim != 3 or start.shape[1:] != (4, 2):
        raise ValueError(f"corners_px must have shape (4, 2) or (N, 4, 2), got {start.shape}")
    if len(start) == 0:
        return start.copy()
    img = np.asarray(gray, dtype=np.float32)
    sides = np.linalg.norm(np.roll(start, -1, 1) - start, axis=2) / get_family(
        family).border_bits
    bit = sides.mean(axis=1)
    prof = _profiles(bit)
    c = start.copy()
    good = np.ones(len(start), bool)
    for _ in range(iterations):
        points, ok, usable = _edge_points(img, c, prof)
        corners, meets = _intersect_sides(*_fit_side_lines(points, ok))
        good &= usable & meets
        # A tag that failed once starts every later pass from its input again.
        c = np.where(good[:, None, None], corners, start)
    moved = np.linalg.norm(c - start, axis=2).max(axis=1)
    # Half a mean bit, or a whole bit of the shortest side: a tag seen at a grazing angle
    # (a webcam's) has bits far narrower one way than the mean, and keeps the older limit.
    limit = np.maximum(np.maximum(0.5 * bit, MAX_MOVE_BITS * sides.min(axis=1)), 1.0)
    good &= moved <= limit
    out = np.where(good[:, None, None], c, start)
    return out[0] if single else out


__all__ = ["refine_corners"]

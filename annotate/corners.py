"""Tag corners matched to their floor coordinates, and the floor-to-image homography they fix.

The grid's tags give point pairs: the floor position of each outer border corner (grid.json,
frame G, :math:`z = 0`) and where it appears in the image (:mod:`hitme.tags`, OpenCV pixel
convention). :func:`match_corners` pairs them; :func:`fit_homography` is the plane-to-image
mapping they define (the camera itself is solved in :mod:`annotate.rectification`).
"""

# Symbols of the DLT: H homography, T conditioning transforms (STYLE.md 6).
# ruff: noqa: N806

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from annotate.errors import RectificationError

FRAME_QUAD_DECIMATE = 2.0
"""pupil-apriltags' quad decimation for the tags of a video frame (the quads found on a
half-size image, the corners refined at full size): the first keyframe, the tags it missed
looked for on later ones (:mod:`annotate.keyframes`) and the debug panels alike."""


@dataclass(frozen=True)
class CornerSet:
    """Matched tag corners: image ``(M, 2)`` px, floor ``(M, 3)`` m (z = 0), tag id per corner."""

    image_px: NDArray[np.float64]
    floor_m: NDArray[np.float64]
    tag_ids: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.image_px)

    def subset(self, keep: NDArray[np.bool_]) -> CornerSet:
        return CornerSet(self.image_px[keep], self.floor_m[keep], self.tag_ids[keep])


def match_corners(
    ids: NDArray[np.int64], corners_px: NDArray[np.float64],
    grid_ids: NDArray[np.int64], grid_corners_m: NDArray[np.float64], source: str = "video",
) -> CornerSet:
    """Pair detected tag corners with their floor coordinates from grid.json.

    Parameters
    ----------
    ids : ndarray, shape (N,)
        Detected tag ids.
    corners_px : ndarray, shape (N, 4, 2)
        Their corners, grid.json order (docs/formats.md) (TL, TR, BR, BL), OpenCV pixel convention.
    grid_ids : ndarray, shape (T,)
    grid_corners_m : ndarray, shape (T, 4, 2)
        From ``GridSpec.tag_corners_m()``.

    Raises
    ------
    RectificationError
        A detected id is not in the grid (wrong grid.json for this footage).

    Examples
    --------
    >>> g = np.array([[[0, 0], [1, 0], [1, 1], [0, 1]]], float)
    >>> c = match_corners(np.array([7]), g * 100, np.array([7]), g)
    >>> c.floor_m.shape, c.tag_ids.tolist()
    ((4, 3), [7, 7, 7, 7])
    """
    ids = np.asarray(ids, dtype=np.int64).ravel()
    corners_px = np.asarray(corners_px, dtype=np.float64)
    if corners_px.shape != (len(ids), 4, 2):
        raise ValueError(f"corners_px must have shape ({len(ids)}, 4, 2), got {corners_px.shape}")
    lookup = {int(i): k for k, i in enumerate(np.asarray(grid_ids).ravel())}
    unknown = sorted({int(i) for i in ids if int(i) not in lookup})
    if unknown:
        raise RectificationError(
            f"tag id(s) {', '.join(map(str, unknown))} seen in the video are not in grid.json "
            "(wrong grid file for this footage?)", source,
        )
    if len(ids) == 0:
        return CornerSet(np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64))
    floor = np.asarray(grid_corners_m, dtype=np.float64)[[lookup[int(i)] for i in ids]]
    floor3 = np.concatenate([floor, np.zeros((*floor.shape[:2], 1))], axis=2)
    return CornerSet(
        corners_px.reshape(-1, 2), floor3.reshape(-1, 3), np.repeat(ids, 4),
    )


def fit_homography(floor_xy: NDArray[np.float64], image_px: NDArray[np.float64]) -> NDArray:
    """Least-squares floor-to-image homography ``H`` (3, 3), DLT on conditioned points.

    Both point sets are centred on their centroid and scaled so that their RMS distance from
    it is sqrt(2) (Hartley normalisation [1]_: the mean point is then near (1, 1)), the
    direct linear transform solved by SVD [2]_, and the result un-normalised; ``H[2, 2] = 1``.

    References
    ----------
    .. [1] Hartley, R. I., "In defense of the eight-point algorithm", IEEE Transactions on
       Pattern Analysis and Machine Intelligence 19(6), 580-593, 1997.
    .. [2] Hartley, R. and Zisserman, A., "Multiple View Geometry in Computer Vision", 2nd ed.,
       Cambridge University Press, 2004: Algorithm 4.2 (normalised DLT for 2D homographies).

    Examples
    --------
    >>> H0 = np.array([[100., 5, 300], [2, 110, 200], [1e-3, 2e-3, 1]])
    >>> xy = np.random.default_rng(0).uniform(0, 4, (20, 2))
    >>> p = np.c_[xy, np.ones(20)] @ H0.T
    >>> bool(np.allclose(fit_homography(xy, p[:, :2] / p[:, 2:]), H0))
    True
    """
    a = np.asarray(floor_xy, dtype=np.float64)
    b = np.asarray(image_px, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2 or len(a) < 4:
        raise ValueError(f"need two (N >= 4, 2) point sets, got {a.shape} and {b.shape}")

    def conditioner(p):
        c = p.mean(axis=0)
        s = np.sqrt(2) / np.sqrt(((p - c) ** 2).sum(axis=1).mean())
        return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])

    Ta, Tb = conditioner(a), conditioner(b)
    an = np.c_[a, np.ones(len(a))] @ Ta.T
    bn = np.c_[b, np.ones(len(b))] @ Tb.T
    rows = []
    for (x, y, _), (u, v, _) in zip(an, bn, strict=True):
        rows.append([x, y, 1, 0, 0, 0, -u * x, -u * y, -u])
        rows.append([0, 0, 0, x, y, 1, -v * x, -v * y, -v])
    _, _, Vt = np.linalg.svd(np.asarray(rows))
    Hn = Vt[-1].reshape(3, 3)
    H = np.linalg.inv(Tb) @ Hn @ Ta
    return H / H[2, 2]

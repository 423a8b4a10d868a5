r"""Camera calibration for the tracker (paper §1.2.1, §1.2.3).

* :func:`focal_from_ball` — the paper's quick calibration: the ball at a known depth ``y``
  with image radius ``r`` gives, by eq. 3 with :math:`d' = 2r`, :math:`f = y \cdot 2r / d`.
* :func:`calibrate_chessboard` and :func:`calibrate_tag_grid` — the full OpenCV model
  (intrinsics and distortion, eqs. 4–8) from several views of a chessboard or of the
  project's AprilTag floor grid (``grid.json``), the better alternative: the target's
  points are found here, the calibration itself (σ, outliers, degeneracy) is
  :func:`hitme.calibration.calibrate_views`.
* :func:`fit_focal_curves` — the paper's range-dependent focal corrections (§1.2.3) fitted to a
  user's own measurements with SciPy.

References
----------
.. [1] Z. Zhang, "A flexible new technique for camera calibration", *IEEE Transactions on
   Pattern Analysis and Machine Intelligence* 22(11), 1330–1334, 2000 (what
   ``cv2.calibrateCamera`` implements).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import curve_fit

from hitme.calibration import MIN_VIEWS as MIN_CALIBRATION_VIEWS
from hitme.calibration import Calibration, calibrate_views
from hitme.camera import CameraModel
from hitme.errors import CalibrationError as HitmeCalibrationError
from track.errors import CalibrationError
from track.pinhole import DEFAULT_BALL_DIAMETER_M, FocalCurves

MIN_VIEWS = MIN_CALIBRATION_VIEWS


def focal_from_ball(r_px: ArrayLike, depth_m: ArrayLike, ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M):
    """Focal length in pixels from the ball at a known depth (eq. 3 inverted, §1.2.1).

    Examples
    --------
    >>> round(float(focal_from_ball(25.5, 2.0, 0.17)), 9)
    600.0
    """
    if not ball_diameter_m > 0:
        raise ValueError("ball_diameter_m must be > 0")
    return np.asarray(depth_m, dtype=np.float64) * 2.0 * np.asarray(r_px, float) / ball_diameter_m


def pinhole_camera(focal_px: float, width: int, height: int) -> CameraModel:
    """A distortion-free camera with square pixels and the principal point at the centre."""
    if not focal_px > 0:
        raise CalibrationError(f"focal length must be > 0, got {focal_px}")
    k = np.array([[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0],
                  [0.0, 0.0, 1.0]])
    return CameraModel(k, np.zeros(5), int(width), int(height))


def _calibrate(object_points, image_points, size_wh, source: str,
               model: str = "pinhole5") -> Calibration:
    """:func:`hitme.calibration.calibrate_views`, its errors as the tracker's."""
    try:
        return calibrate_views(object_points, image_points, size_wh, model, source)
    except HitmeCalibrationError as exc:
        raise CalibrationError(exc.message, exc.source) from None


def calibrate_chessboard(
    images_gray: Sequence[ArrayLike], pattern: tuple[int, int], square_m: float,
    model: str = "pinhole5",
) -> Calibration:
    """Intrinsics and distortion from views of a chessboard.

    Parameters
    ----------
    images_gray : sequence of ndarray (H, W) uint8
    pattern : (int, int)
        Inner corners per row and per column.
    square_m : float
        Side of a square, metres.
    """
    if not square_m > 0:
        raise ValueError("square_m must be > 0")
    cols, rows = pattern
    board = np.zeros((cols * rows, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    obj, img, size = [], [], None
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    for gray in images_gray:
        g = np.asarray(gray, np.uint8)
        size = (g.shape[1], g.shape[0])
        found, corners = cv2.findChessboardCorners(g, (cols, rows))
        if not found:
            continue
        corners = cv2.cornerSubPix(g, corners, (5, 5), (-1, -1), criteria)
        obj.append(board)
        img.append(corners.reshape(-1, 2))
    return _calibrate(obj, img, size or (0, 0), "chessboard", model)


def calibrate_tag_grid(images_gray: Sequence[ArrayLike], grid_path,
                       model: str = "pinhole5") -> Calibration:
    """Intrinsics and distortion from views of the AprilTag floor grid (``grid.json``).

    Each view's tag corners (grid.json order (docs/formats.md)) are matched by id to their floor coordinates.
    """
    from hitme.gridfile import load_grid
    from hitme.tags import detect_tags

    spec = load_grid(grid_path)
    ids, corners_m = spec.tag_corners_m()
    lookup = {int(i): c for i, c in zip(ids, corners_m, strict=True)}
    obj, img, size = [], [], None
    for gray in images_gray:
        g = np.asarray(gray, np.uint8)
        size = (g.shape[1], g.shape[0])
        found = detect_tags(g, spec.family, expected_ids=ids)
        if len(found) < 2:
            continue
        floor = np.concatenate([lookup[int(i)] for i in found.ids])
        obj.append(np.column_stack([floor, np.zeros(len(floor))]))
        img.append(found.corners_px.reshape(-1, 2))
    return _calibrate(obj, img, size or (0, 0), str(grid_path), model)


def _lateral(x, a, b, c):
    return a * (1.0 - np.exp(-(np.abs(x) ** b) / c))


@dataclass(frozen=True)
class FocalFit:
    """Fitted focal curves and their residuals (pixels)."""

    curves: FocalCurves
    depth_rms_px: float
    lateral_rms_px: float
    depth_points: int
    lateral_points: int


def fit_focal_curves(
    r_px: ArrayLike, f_depth_px: ArrayLike, offset_px: ArrayLike, f_lateral_px: ArrayLike,
    *, initial: FocalCurves | None = None,
) -> FocalFit:
    r"""Fit :math:`f_y(r) = a_y - b_y (r - r_0)^2` and :math:`f(x') = a(1 - e^{-|x'|^b/c})`.

    Parameters
    ----------
    r_px, f_depth_px : array_like, shape (N,)
        Hough radii and the depth focal lengths they need (:func:`focal_samples`).
    offset_px, f_lateral_px : array_like, shape (M,)
        Offsets from the image centre (x' or z') and the lateral focal lengths they need.

    Examples
    --------
    >>> truth = FocalCurves(a_y=400.0, b_y=0.3, r0_px=30.0, a=700.0, b=0.6, c=6.0)
    >>> r = np.linspace(18, 45, 30); x = np.linspace(5, 300, 40)
    >>> fit = fit_focal_curves(r, truth.depth(r), x, truth.lateral(x))
    >>> [round(v, 4) for v in fit.curves.to_dict().values()]
    [400.0, 0.3, 30.0, 700.0, 0.6, 6.0]
    """
    initial = FocalCurves() if initial is None else initial
    r = np.asarray(r_px, float)
    fd = np.asarray(f_depth_px, float)
    x = np.abs(np.asarray(offset_px, float))
    fl = np.asarray(f_lateral_px, float)
    if r.shape != fd.shape or x.shape != fl.shape or r.ndim != 1 or x.ndim != 1:
        raise ValueError("r_px/f_depth_px and offset_px/f_lateral_px must be pairs of (N,) arrays")
    if len(r) < 3 or np.ptp(r) == 0:
        raise CalibrationError(f"need at least 3 distinct radii for the depth curve, got {len(r)}")
    if len(x) < 3 or np.ptp(x) == 0:
        raise CalibrationError(f"need at least 3 distinct offsets for the lateral curve, got {len(x)}")
    c2, c1, c0 = np.polyfit(r, fd, 2)
    if c2 == 0:
        raise CalibrationError("the depth focal lengths do not vary quadratically with the radius")
    r0 = -c1 / (2.0 * c2)
    a_y = c0 - c1**2 / (4.0 * c2)
    try:
        (a, b, c), _ = curve_fit(
            _lateral, x, fl, p0=(initial.a, initial.b, initial.c),
            bounds=([1e-6, 1e-3, 1e-6], [np.inf, 5.0, np.inf]), maxfev=20000,
        )
    except (RuntimeError, ValueError) as exc:
        raise CalibrationError(f"the lateral focal curve did not converge ({exc})") from None
    curves = FocalCurves(float(a_y), float(-c2), float(r0), float(a), float(b), float(c))
    return FocalFit(
        curves,
        float(np.sqrt(np.mean((curves.depth(r) - fd) ** 2))),
        float(np.sqrt(np.mean((curves.lateral(x) - fl) ** 2))),
        len(r), len(x),
    )


def focal_samples(
    u_px: ArrayLike, v_px: ArrayLike, r_px: ArrayLike, position_p_m: ArrayLike,
    principal_px: tuple[float, float], ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M,
    min_offset_px: float = 3.0,
):
    """The focal lengths each measurement of the ball at a known position in P requires.

    Depth (the paper's reading of eq. 3, :math:`y = d f_y / r`): :math:`f_y = y r / d`. Lateral
    (eq. 2): :math:`f = y x' / x` and :math:`f = y z' / z`, for offsets of at least
    ``min_offset_px`` (near the centre the ratio is ill-conditioned).

    Returns
    -------
    r_px, f_depth_px, offset_px, f_lateral_px : ndarray
    """
    u, v, r = (np.asarray(a, float) for a in (u_px, v_px, r_px))
    p = np.asarray(position_p_m, float)
    if p.shape != (len(u), 3):
        raise ValueError(f"position_p_m must have shape ({len(u)}, 3), got {p.shape}")
    f_depth = p[:, 1] * r / ball_diameter_m
    xp, zp = u - principal_px[0], principal_px[1] - v
    offsets, f_lat = [], []
    for off, coord in ((xp, p[:, 0]), (zp, p[:, 2])):
        keep = (np.abs(off) >= min_offset_px) & (np.abs(coord) > 1e-9)
        offsets.append(np.abs(off[keep]))
        f_lat.append(p[keep, 1] * off[keep] / coord[keep])
    return r, f_depth, np.concatenate(offsets), np.concatenate(f_lat)


def curves_to_dict(curves: FocalCurves) -> dict:
    return {"format": "hitme.track.focal_curves", "version": 1, **curves.to_dict()}


def curves_from_dict(doc: dict, source: str | None = None) -> FocalCurves:
    """Read focal curves written by ``track fit-focal``."""
    try:
        values = {k: float(doc[k]) for k in ("a_y", "b_y", "r0_px", "a", "b", "c")}
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"not a focal-curves file ({exc})", source) from None
    return FocalCurves(**values)

r"""Camera calibration: OpenCV's pinhole or fisheye model from views of a planar target, checked.

The one home of the intrinsics' estimation (paper eqs. 4-8): :func:`calibrate_views` takes,
for each view, the target's points on its own plane (z = 0, metres) and where they were seen
(pixels), and returns a :class:`Calibration` with

* the camera (pinhole with 5, 8 or 14 distortion coefficients, or fisheye with 4:
  :data:`MODELS`);
* every parameter's standard deviation, from the covariance of the fit
  (``cv2.calibrateCameraExtended``'s ``stdDeviationsIntrinsics``; for the fisheye model, which
  ``cv2.fisheye.calibrate`` gives none, :func:`fisheye_sigma`);
* every view's RMS reprojection error, and the views dropped as outliers by the rule of
  :func:`outlier_views` (the camera is then recalibrated without them);
* the spread of the target's normals in the camera frame, and warnings.

A calibration that cannot determine its focal length is not returned with a tiny RMS: when
all views see the target from nearly the same direction (normal spread below
:data:`MIN_NORMAL_SPREAD_DEG`, Zhang's degenerate case [1]_: one homography per orientation
gives no constraint on the focal length) :class:`DegenerateViewsError` is raised; when the
focal length's σ exceeds :data:`MAX_FOCAL_REL_SIGMA` of it, a warning states the σ.

References
----------
.. [1] Z. Zhang, "A flexible new technique for camera calibration", *IEEE Transactions on
   Pattern Analysis and Machine Intelligence* 22(11), 1330-1334, 2000.
"""

# R for rotations, K for the camera matrix, as in hitme/camera.py.
# ruff: noqa: N803, N806

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.camera import CameraModel
from hitme.errors import CalibrationError
from hitme.lens import FISHEYE, PINHOLE

MODELS: dict[str, tuple[int, int]] = {
    "pinhole5": (5, 0),
    "pinhole8": (8, cv2.CALIB_RATIONAL_MODEL),
    "pinhole14": (14, cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL
                  | cv2.CALIB_TILTED_MODEL),
    "fisheye": (4, cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
                | cv2.fisheye.CALIB_CHECK_COND),
}
"""Lens model name -> (distortion coefficients, OpenCV calibration flags); ``fisheye`` is
``cv2.fisheye.calibrate``'s model (:mod:`hitme.lens`), the others ``cv2.calibrateCamera``'s."""

PARAMETERS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
              "s1", "s2", "s3", "s4", "tau_x", "tau_y")
"""The intrinsics in ``stdDeviationsIntrinsics`` order."""
FISHEYE_PARAMETERS = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
"""The fisheye model's intrinsics, in ``cv2.fisheye.projectPoints``' Jacobian order."""


def parameter_names(model: str) -> tuple[str, ...]:
    """The names of a model's intrinsics (:data:`MODELS`), in the order of its coefficients.

    Examples
    --------
    >>> parameter_names("fisheye")[4:], parameter_names("pinhole5")[4:]
    (('k1', 'k2', 'k3', 'k4'), ('k1', 'k2', 'p1', 'p2', 'k3'))
    """
    if model == FISHEYE:
        return FISHEYE_PARAMETERS
    return PARAMETERS[:4 + MODELS[model][0]]

MIN_VIEWS = 3
MIN_NORMAL_SPREAD_DEG = 10.0
"""Views whose target normals all lie within this angle of each other are refused."""
MAX_FOCAL_REL_SIGMA = 0.01
"""A focal length whose σ exceeds this fraction of it is reported with a warning."""
OUTLIER_FACTOR = 3.0
OUTLIER_FLOOR_PX = 0.5
MAX_OUTLIER_ROUNDS = 3


class DegenerateViewsError(CalibrationError):
    """All views see the target from nearly the same direction: the focal length is free."""


@dataclass(frozen=True)
class Calibration:
    """A calibrated camera and how well the views determine it.

    Attributes
    ----------
    camera : CameraModel
        Without pose (each view had its own).
    model : str
        A key of :data:`MODELS`.
    rms_px : float
        RMS reprojection error over every point of the views kept.
    sigma : dict of str to float
        Standard deviation of each estimated intrinsic (:data:`PARAMETERS` names), pixels
        for fx, fy, cx, cy, unitless for the distortion.
    view_ids : tuple of int
        Indices (into the input) of the views kept.
    view_errors_px : ndarray, shape (len(view_ids),)
        Each kept view's RMS reprojection error.
    dropped : tuple of (int, float)
        Views dropped as outliers and their RMS error when dropped.
    rvecs, tvecs : ndarray, shape (len(view_ids), 3)
        Each kept view's target pose (target -> camera).
    normal_spread_deg : float
        Largest angle between two kept views' target normals.
    points : int
    warnings : tuple of str
    """

    camera: CameraModel
    model: str
    rms_px: float
    sigma: dict[str, float]
    view_ids: tuple[int, ...]
    view_errors_px: NDArray[np.float64]
    dropped: tuple[tuple[int, float], ...]
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    normal_spread_deg: float
    points: int
    warnings: tuple[str, ...]

    @property
    def views(self) -> int:
        return len(self.view_ids)

    def to_dict(self, labels: Sequence[str] | None = None) -> dict:
        """The calibration's figures, for ``--json`` (arrays as lists); views are named by
        ``labels[view id]`` when given."""
        k = self.camera.camera_matrix
        name = (lambda i: str(i)) if labels is None else (lambda i: labels[i])
        return {"model": self.model, "camera_matrix": k.tolist(),
                "distortion": self.camera.distortion.tolist(), "sigma": self.sigma,
                "rms_px": self.rms_px, "views": self.views, "points": self.points,
                "view_errors_px": dict(zip(map(name, self.view_ids),
                                           self.view_errors_px.tolist(), strict=True)),
                "dropped_views": {name(i): e for i, e in self.dropped},
                "normal_spread_deg": self.normal_spread_deg, "warnings": list(self.warnings)}


def normal_spread_deg(rvecs: ArrayLike) -> float:
    """Largest angle between the target normals (third column of R) of any two views.

    Examples
    --------
    >>> round(normal_spread_deg([[0, 0, 0], [0.2, 0, 0], [0, -0.1, 0]]), 3)
    12.795
    """
    r = np.asarray(rvecs, np.float64).reshape(-1, 3)
    normals = np.array([cv2.Rodrigues(v)[0][:, 2] for v in r])
    cos = np.clip(normals @ normals.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


def outlier_views(errors_px: ArrayLike) -> NDArray[np.int64]:
    """The views whose RMS error exceeds both :data:`OUTLIER_FACTOR` times the median view's
    and :data:`OUTLIER_FLOOR_PX` (positions into ``errors_px``).

    Examples
    --------
    >>> outlier_views([0.2, 0.25, 0.3, 2.0, 0.6]).tolist()
    [3]
    """
    e = np.asarray(errors_px, np.float64)
    limit = max(OUTLIER_FACTOR * float(np.median(e)), OUTLIER_FLOOR_PX)
    return np.flatnonzero(e > limit)


def _fit(obj, img, size_wh, model: str):
    if model == FISHEYE:
        return _fit_fisheye(obj, img, size_wh)
    n_coeffs, flags = MODELS[model]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, dist, rvecs, tvecs, std, _, per_view = cv2.calibrateCameraExtended(
        obj, img, size_wh, None, None, flags=flags, criteria=crit)
    n_par = 4 + n_coeffs
    sigma = {PARAMETERS[i]: float(std.ravel()[i]) for i in range(n_par)}
    d = np.zeros(n_coeffs)
    d[:min(n_coeffs, dist.size)] = dist.ravel()[:n_coeffs]
    return (float(rms), K, d, np.array(rvecs).reshape(-1, 3), np.array(tvecs).reshape(-1, 3),
            sigma, np.asarray(per_view, np.float64).ravel())


def _fit_fisheye(obj, img, size_wh):
    """:func:`_fit` of the fisheye model: ``cv2.fisheye.calibrate`` (extrinsics recomputed,
    no skew, ill-conditioned views refused), σ from :func:`fisheye_sigma`."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    o = [np.asarray(v, np.float64).reshape(-1, 1, 3) for v in obj]
    i = [np.asarray(v, np.float64).reshape(-1, 1, 2) for v in img]
    try:
        rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(o, i, size_wh, None, None,
                                                        flags=MODELS[FISHEYE][1], criteria=crit)
    except cv2.error as exc:
        # CALIB_CHECK_COND: a view whose target fills too little of the image or is seen
        # edge-on makes the extrinsics' solve ill-conditioned.
        raise CalibrationError("the fisheye calibration is ill-conditioned (OpenCV: "
                               f"{_cv_message(exc)}): drop views where the target is small, "
                               "blurred or seen edge-on") from None
    rv, tv = np.array(rvecs).reshape(-1, 3), np.array(tvecs).reshape(-1, 3)
    d = np.asarray(D, np.float64).ravel()
    sigma, per_view = fisheye_sigma(o, i, K, d, rv, tv)
    return float(rms), K, d, rv, tv, sigma, per_view


def _cv_message(exc: Exception) -> str:
    """OpenCV's error without its file and line: the text after the last ``error: (...)``."""
    text = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
    return text.split(") ", 1)[-1].strip()


def fisheye_sigma(obj, img, K, d, rvecs, tvecs) -> tuple[dict[str, float], NDArray[np.float64]]:
    r"""Each fisheye intrinsic's σ and each view's RMS reprojection error.

    ``cv2.fisheye.calibrate`` states no standard deviations: the covariance is
    :math:`\hat\sigma^2 (J^T J)^{-1}` with :math:`J` the reprojection's Jacobian by the 8
    intrinsics (skew fixed) and every view's 6 pose parameters (``cv2.fisheye.projectPoints``'
    analytic Jacobian) and :math:`\hat\sigma^2` the residuals' variance.
    """
    n_views = len(obj)
    blocks, res, per_view = [], [], []
    for k in range(n_views):
        px, jac = cv2.fisheye.projectPoints(obj[k], rvecs[k].reshape(3, 1),
                                            tvecs[k].reshape(3, 1), K, d)
        r = (px - img[k]).reshape(-1)
        res.append(r)
        per_view.append(float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2)))
        J = np.zeros((len(r), 8 + 6 * n_views))
        J[:, :8] = jac[:, :8]
        J[:, 8 + 6 * k: 14 + 6 * k] = jac[:, 8:14]
        blocks.append(J)
    J, r = np.concatenate(blocks), np.concatenate(res)
    dof = max(len(r) - J.shape[1], 1)
    cov = float(r @ r) / dof * np.linalg.pinv(J.T @ J)
    sd = np.sqrt(np.clip(np.diag(cov)[:8], 0.0, None))
    return dict(zip(FISHEYE_PARAMETERS, map(float, sd), strict=True)), np.array(per_view)


def _check_inputs(object_points, image_points, model: str, source: str | None):
    if model not in MODELS:
        raise CalibrationError(f"unknown lens model {model!r} (known: {', '.join(MODELS)})",
                               source)
    if len(object_points) != len(image_points):
        raise ValueError("object_points and image_points must have one entry per view")
    obj, img = [], []
    for o, i in zip(object_points, image_points, strict=True):
        o = np.asarray(o, np.float64)
        if o.shape[-1] == 2:
            o = np.concatenate([o, np.zeros(o.shape[:-1] + (1,))], axis=-1)
        o = o.reshape(-1, 3)
        obj.append(o.astype(np.float32))
        img.append(np.asarray(i, np.float32).reshape(-1, 1, 2))
    if len(obj) < MIN_VIEWS:
        raise CalibrationError(f"the target was found in {len(obj)} view(s); need at least "
                               f"{MIN_VIEWS}, seen from different angles", source)
    return obj, img


def calibrate_views(object_points: Sequence[ArrayLike], image_points: Sequence[ArrayLike],
                    size_wh: tuple[int, int], model: str = "pinhole5",
                    source: str | None = None) -> Calibration:
    """Calibrate a camera from views of a planar target (Zhang's method [1]_).

    Parameters
    ----------
    object_points : sequence of array_like, shape (N_i, 3) or (N_i, 2)
        Each view's target points on the target's plane, metres (z = 0).
    image_points : sequence of array_like, shape (N_i, 2)
        Where they were seen, pixels.
    size_wh : (int, int)
        Image width and height.
    model : str
        A key of :data:`MODELS`: a pinhole lens with 5, 8 or 14 coefficients, or the
        fisheye lens (``cv2.fisheye.calibrate``, σ from :func:`fisheye_sigma`).
    source : str, optional
        Named in errors (the images, the video).

    Raises
    ------
    CalibrationError
        Fewer than :data:`MIN_VIEWS` views (before or after dropping outliers); a fisheye
        fit OpenCV finds ill-conditioned.
    DegenerateViewsError
        The views' target normals spread by less than :data:`MIN_NORMAL_SPREAD_DEG`.
    """
    obj, img = _check_inputs(object_points, image_points, model, source)
    size = (int(size_wh[0]), int(size_wh[1]))
    keep = np.arange(len(obj))
    dropped: list[tuple[int, float]] = []
    for rnd in range(MAX_OUTLIER_ROUNDS + 1):
        rms, K, d, rvecs, tvecs, sigma, per_view = _fit(
            [obj[i] for i in keep], [img[i] for i in keep], size, model)
        bad = outlier_views(per_view)
        if rnd == MAX_OUTLIER_ROUNDS or not bad.size or len(keep) - bad.size < MIN_VIEWS:
            break
        dropped += [(int(keep[b]), float(per_view[b])) for b in bad]
        keep = np.delete(keep, bad)
    spread = normal_spread_deg(rvecs)
    _check_degenerate(spread, K, sigma, len(keep), source)
    warnings = _warnings(K, sigma, dropped)
    camera = CameraModel(K, d, *size, model=FISHEYE if model == FISHEYE else PINHOLE)
    return Calibration(camera, model, rms, sigma, tuple(int(i) for i in keep), per_view,
                       tuple(dropped), rvecs, tvecs, spread,
                       int(sum(len(obj[i]) for i in keep)), warnings)


def _check_degenerate(spread: float, K, sigma: dict[str, float], n: int,
                      source: str | None) -> None:
    if spread < MIN_NORMAL_SPREAD_DEG:
        raise DegenerateViewsError(
            f"all {n} views see the target from nearly the same direction (normals within "
            f"{spread:.1f} deg, need {MIN_NORMAL_SPREAD_DEG:g}): the focal length is "
            f"undetermined (fx = {K[0, 0]:.0f} +- {sigma['fx']:.0f} px); add views with the "
            "target tilted by 20-45 deg towards each side and corner of the image", source)


def _warnings(K, sigma: dict[str, float], dropped) -> tuple[str, ...]:
    out = []
    for name, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if not sigma[name] <= MAX_FOCAL_REL_SIGMA * f:
            out.append(f"the focal length is poorly determined: {name} = {f:.1f} +- "
                       f"{sigma[name]:.1f} px ({100 * sigma[name] / f:.1f} %, limit "
                       f"{100 * MAX_FOCAL_REL_SIGMA:g} %); add views with the target tilted "
                       "by 20-45 deg about both image axes")
    if dropped:
        out.append(f"{len(dropped)} view(s) dropped as outliers (RMS error above "
                   f"{OUTLIER_FACTOR:g}x the median view's and {OUTLIER_FLOOR_PX:g} px): "
                   + ", ".join(f"{i} ({e:.2f} px)" for i, e in dropped))
    return tuple(out)


def select_spread_views(features: ArrayLike, n: int) -> NDArray[np.int64]:
    """Up to ``n`` rows of ``features`` far from one another (greedy farthest-point order,
    starting with the first row), sorted: the well-spread views of a video.

    Examples
    --------
    >>> select_spread_views([[0, 0], [0.1, 0], [1, 0], [1, 1], [0.9, 1]], 3).tolist()
    [0, 2, 3]
    """
    f = np.asarray(features, np.float64)
    if len(f) <= n:
        return np.arange(len(f))
    chosen = [0]
    dist = np.linalg.norm(f - f[0], axis=1)
    while len(chosen) < n:
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(f - f[i], axis=1))
    return np.array(sorted(chosen))


def calibration_notes(cal: Calibration) -> dict[str, object]:
    """The extra keys a calibrated camera file records (docs/formats.md, "Camera file"):
    the model's name, the RMS error, the views used and every intrinsic's σ."""
    names = parameter_names(cal.model)
    return {"calibration_model": cal.model, "avg_reprojection_error": float(cal.rms_px),
            "calibration_views": int(cal.views),
            "calibration_normal_spread_deg": float(cal.normal_spread_deg),
            "intrinsics_sigma": np.array([[cal.sigma[n] for n in names[:4]]]),
            "distortion_sigma": np.array([[cal.sigma[n] for n in names[4:]]])}


def calibration_lines(cal: Calibration, labels: Sequence[str] | None = None) -> list[str]:
    """The calibration as a person reads it: every parameter with its σ, every view's error,
    the views dropped (named by ``labels[view id]`` when given)."""
    name = (lambda i: str(i)) if labels is None else (lambda i: labels[i])
    k, d = cal.camera.camera_matrix, cal.camera.distortion
    values = [k[0, 0], k[1, 1], k[0, 2], k[1, 2], *d]
    names = parameter_names(cal.model)
    lines = [f"{cal.model}: rms {cal.rms_px:.3f} px over {cal.views} views ({cal.points} "
             f"points), target normals spread {cal.normal_spread_deg:.1f} deg"]
    lines += [f"  {n:6s} {v:12.6g} +- {cal.sigma[n]:.3g}{' px' if i < 4 else ''}"
              for i, (n, v) in enumerate(zip(names, values, strict=True))]
    lines.append("  view errors (px): " + ", ".join(
        f"{name(i)}: {e:.3f}" for i, e in zip(cal.view_ids, cal.view_errors_px, strict=True)))
    if cal.dropped:
        lines.append("  dropped views (px): " + ", ".join(f"{name(i)}: {e:.3f}"
                                                          for i, e in cal.dropped))
    return lines

r"""From tag corners to the overhead camera's model: pose, intrinsics, residuals, floor covariance.

The tag corners matched to grid.json (:mod:`annotate.corners`) give point pairs, floor
(frame G, :math:`z = 0`) to image. :func:`rectify_tags` turns them into a camera
(:class:`Rectification`), in one of these ways (:class:`RectificationMethod`):

``pnp`` (``--camera`` given)
    Intrinsics and distortion are known; the pose :math:`(R, t)` with :math:`X_{cv} = R X_g + t`
    is solved over all corners (RANSAC, then Levenberg-Marquardt on the inliers, then a
    3-sigma trim). Its covariance is :math:`\hat\sigma^2 (J^T J)^{-1}`.
``calibrated`` (no camera file)
    ``cv2.calibrateCamera`` on the planar corners (Zhang's method [1]_): one focal length
    (square pixels), the principal point, ``k1, k2`` radial and ``p1, p2`` tangential
    distortion (:data:`CALIB_FLAGS`). A single static view of a plane fixes the focal
    length only through its perspective, so a near-overhead camera gets a focal length with
    a real uncertainty, from the profile of the calibration's chi^2 over f; it is reported
    (``sigma_f_px``) and enters the bounce error bars through the floor covariance.
``homography`` (the tags cannot fix f)
    The tags still fix the floor-to-image mapping for any focal length: f is guessed, with
    a warning, and then self-calibrated by gravity from the ball's flights
    (:func:`annotate.selfcal.focal_from_flights`, method ``gravity``); so is a focal
    length the tags fix only loosely (``sigma_f_px`` above :data:`SELF_CALIBRATE_ABOVE`).

Residuals are reported in pixels and in millimetres on the floor, for all corners and for
each tag left out of the fit and predicted from the others (leave-one-tag-out). The pose's
(and the focal length's) uncertainty is mapped to the floor by :func:`floor_covariance`.

References
----------
.. [1] Zhang, Z., "A flexible new technique for camera calibration", IEEE Transactions on
   Pattern Analysis and Machine Intelligence 22(11), 1330-1334, 2000.
"""

# OpenCV's and the equations' symbols: K camera matrix, J Jacobian (STYLE.md 6).
# ruff: noqa: N803, N806

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from annotate import pose
from annotate.corners import CornerSet, match_corners
from annotate.errors import RectificationError
from annotate.lenscheck import check_lens_model
from hitme.camera import CameraModel
from hitme.gridfile import GridSpec
from hitme.tag_orientation import check_tag_orientation
from hitme.tags import TagDetections


class RectificationMethod(enum.StrEnum):
    """How the camera was determined (the summary's ``rectification.method``)."""

    PNP = "pnp"
    """Intrinsics from the camera file, pose from the tags."""
    CALIBRATED = "calibrated"
    """Intrinsics calibrated from the tags."""
    HOMOGRAPHY = "homography"
    """The tags fix the floor-to-image mapping but not the focal length (guessed)."""
    GRAVITY = "gravity"
    """As ``homography``, the focal length then self-calibrated from the flights."""


SELF_CALIBRATE_ABOVE = 0.015
"""A focal length the tags fix more loosely than this (relative sigma) is self-calibrated
from the tags and the flights together (:func:`annotate.selfcal.focal_from_flights`); the
hd preset's 14 degree tilt gives the tags alone 1.2 %, 3-5 degrees 1.7-4 %."""

CALIB_FLAGS = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_FIX_K3
"""calibrateCamera flags: one focal length, principal point, k1 k2 p1 p2."""


@dataclass(frozen=True)
class Rectification:
    """The overhead camera as the tags determine it.

    Attributes
    ----------
    camera : CameraModel
        Intrinsics, distortion and pose (G -> CV).
    method : RectificationMethod
    pose_covariance : ndarray, shape (6, 6)
        Of ``(rvec, tvec)``, from the corner residuals.
    corners : CornerSet
        The inlier corners used.
    rms_px, rms_mm : float
        Reprojection residual of the inliers, pixels and floor millimetres.
    leave_one_out : list of dict
        Per held-out tag: ``id``, ``rms_px``, ``rms_mm``.
    n_outliers : int
    sigma_f_px : float
        Uncertainty of the focal length (0 when given by the camera file).
    warnings : list of str
    """

    camera: CameraModel
    method: RectificationMethod
    pose_covariance: NDArray[np.float64]
    corners: CornerSet
    rms_px: float
    rms_mm: float
    leave_one_out: list[dict]
    n_outliers: int
    sigma_f_px: float = 0.0
    warnings: list[str] = field(default_factory=list)
    focal_shift_camera: CameraModel | None = None
    """The camera recalibrated with its focal length one sigma higher (everything else
    refitted): how the focal length's uncertainty moves points off the floor."""
    tag_test: dict | None = None
    """The chi^2 test of the leave-one-tag-out offsets against the detection noise
    (:func:`tag_residual_test`); None without leave-one-out residuals."""
    lens_shift: tuple | None = None
    """Per throw, (K, 3): how its bounces' (t, x, y) move when the focal length is one sigma
    longer, through the throw's refit (:func:`annotate.selfcal.lens_in_fits`; its outer
    product is in the fits' covariances already). Signed, since the one focal length moves
    every bounce at once; None while only :attr:`focal_shift_camera` says it."""
    keyframes: dict | None = None
    """How the keyframes' corners were pooled (:meth:`annotate.keyframes.PooledCorners.
    summary`); None when only one keyframe's were read (with a camera file)."""

    @property
    def lens_covariance(self) -> tuple | None:
        """Per throw, (K, 3, 3): the outer product of :attr:`lens_shift`, the focal length's
        term in its bounces' (t, x, y) covariances; None without a shift."""
        if self.lens_shift is None:
            return None
        return tuple(np.einsum("ki,kj->kij", d, d) for d in self.lens_shift)

    def summary(self) -> dict:
        loo = [d["rms_px"] for d in self.leave_one_out]
        loo_mm = [d["rms_mm"] for d in self.leave_one_out]
        c = self.camera
        return {
            "method": RectificationMethod(self.method).value,
            "tags": int(len(np.unique(self.corners.tag_ids))),
            "corners": len(self.corners),
            "outlier_corners": self.n_outliers,
            "rms_px": self.rms_px,
            "rms_mm": self.rms_mm,
            "leave_one_tag_out_rms_px": float(np.sqrt(np.mean(np.square(loo)))) if loo else None,
            "leave_one_tag_out_rms_mm": float(np.sqrt(np.mean(np.square(loo_mm))))
            if loo_mm else None,
            "leave_one_tag_out_max_mm": float(np.max(loo_mm)) if loo_mm else None,
            "focal_px": float(c.camera_matrix[0, 0]),
            "sigma_focal_px": self.sigma_f_px,
            "camera_centre_m": c.centre_g().tolist(),
            "tag_residual_test": self.tag_test,
            "keyframes": self.keyframes,
            "warnings": list(self.warnings),
        }


LAYING_P_VALUE = 1e-3
"""The chi^2 test's false-alarm rate: below it the tags do not lie where grid.json says."""

LAYING_MIN_MM = 1.0
"""A tag off by less than this is not worth a warning, however significant."""


def tag_residual_test(camera: CameraModel, corners: CornerSet, leave_one_out: list[dict],
                      worst: int = 5) -> dict | None:
    r"""Do the tags lie where grid.json says? A chi^2 test of the leave-one-tag-out offsets.

    Each tag predicted from the pose of the others is off in the image by the mean of its
    four corners' residuals, :math:`\bar r_i`. With corner noise :math:`\sigma` per
    coordinate (:func:`annotate.pose.detection_sigma_px`, measured inside the tags) a
    correctly placed tag has :math:`\bar r_i \sim N(0, \sigma_t^2 I)`,
    :math:`\sigma_t^2 = \sigma^2 / 4 \, (1 + 6 / (T - 1))` (its own four corners and the
    six-parameter pose from the other tags), so :math:`\chi^2 = \sum_i |\bar r_i|^2 /
    \sigma_t^2` has :math:`2T` degrees of freedom.

    Returns
    -------
    dict or None
        ``chi2``, ``dof``, ``p_value``, ``sigma_px``, ``laid_badly`` (p below
        :data:`LAYING_P_VALUE` and a tag at least :data:`LAYING_MIN_MM` off) and ``worst``
        (the tags with the largest floor offsets: ``id``, ``offset_mm`` [dx, dy], ``mm``).
        None with fewer than 4 tags left out.
    """
    from scipy.stats import chi2

    if len(leave_one_out) < 4:
        return None
    sigma, _ = pose.detection_sigma_px(camera, corners)
    t = np.array([d["offset_px"] for d in leave_one_out])
    off = np.array([d["offset_mm"] for d in leave_one_out])
    n = len(t)
    var = max(sigma, 1e-3) ** 2 / 4.0 * (1.0 + 6.0 / (n - 1))
    stat = float(np.sum(t**2) / var)
    p = float(chi2.sf(stat, 2 * n))
    size = np.linalg.norm(off, axis=1)
    order = np.argsort(-size)[:worst]
    return {
        "chi2": stat, "dof": 2 * n, "p_value": p, "sigma_px": sigma,
        "laid_badly": bool(p < LAYING_P_VALUE and size.max() >= LAYING_MIN_MM),
        "worst": [{"id": int(leave_one_out[k]["id"]), "offset_mm": off[k].tolist(),
                   "mm": float(size[k])} for k in order],
    }


def tag_test_warning(test: dict | None) -> list[str]:
    """The warning of a failed :func:`tag_residual_test` (none when it passed)."""
    if not test or not test["laid_badly"]:
        return []
    tags = ", ".join(f"{w['id']} ({w['mm']:.1f} mm: {w['offset_mm'][0]:+.1f}, "
                     f"{w['offset_mm'][1]:+.1f})" for w in test["worst"])
    return [f"the tags do not lie where grid.json says: their leave-one-tag-out offsets exceed "
            f"the detection noise (chi2 {test['chi2']:.0f} for {test['dof']} degrees of freedom, "
            f"p {test['p_value']:.1g}, corner noise {test['sigma_px']:.3f} px); worst tags: "
            f"{tags}; measure the grid as laid with `grid survey` and annotate with its "
            f"grid_laid.json"]


def _check_enough(corners: CornerSet, source: str) -> None:
    if len(corners) < 4:
        raise RectificationError(
            f"only {len(corners)} usable tag corner(s) found, need at least 4 "
            "(is the grid in view and in focus?)", source,
        )


def rectify_with_camera(
    corners: CornerSet, camera: CameraModel, source: str = "video", leave_one_out: bool = True,
) -> Rectification:
    """Solve the pose of a camera of known intrinsics from the tag corners (cv2.solvePnP)."""
    _check_enough(corners, source)
    K, dist, model = camera.camera_matrix, camera.distortion, camera.model
    rvec, tvec, keep = pose.trimmed_pose(K, dist, corners, source, model)
    inl = corners.subset(keep)
    cam = CameraModel(K, dist, camera.width, camera.height, rvec, tvec, model=model)
    loo = pose.leave_one_out_residuals(K, dist, inl, rvec, tvec, camera.width, camera.height,
                                       model) if leave_one_out else []
    test = tag_residual_test(cam, inl, loo)
    return Rectification(
        cam, RectificationMethod.PNP, pose.pose_covariance(K, dist, inl, rvec, tvec, model), inl,
        float(np.sqrt(np.mean(pose.reprojection(cam, inl) ** 2))),
        float(np.sqrt(np.mean(pose.floor_error_mm(cam, inl) ** 2))),
        loo, int((~keep).sum()), warnings=tag_test_warning(test), tag_test=test,
    )


def _calibrate(corners: CornerSet, width: int, height: int):
    """``(K, dist, sigma_f)`` calibrated from the planar corners, or None when the tags
    cannot fix the focal length (calibration fails, an implausible f, or its
    profile-likelihood sigma above 25 %).

    Corners beyond 3 sigma of the calibration's reprojection are trimmed (up to 3 times).
    """
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    obj = [corners.floor_m.astype(np.float32).reshape(-1, 1, 3)]
    img = [corners.image_px.astype(np.float32).reshape(-1, 1, 2)]
    flags = CALIB_FLAGS
    try:
        K0 = cv2.initCameraMatrix2D(obj, img, (width, height))
        f0 = float(np.sqrt(K0[0, 0] * K0[1, 1]))
        if not np.isfinite(f0) or f0 <= 0:
            f0 = float(max(width, height))
        K0 = np.array([[f0, 0, cx], [0, f0, cy], [0, 0, 1]])
        keep = np.ones(len(corners), dtype=bool)
        for _ in range(3):
            o = [corners.floor_m[keep].astype(np.float32).reshape(-1, 1, 3)]
            i = [corners.image_px[keep].astype(np.float32).reshape(-1, 1, 2)]
            res = cv2.calibrateCameraExtended(o, i, (width, height), K0.copy(), np.zeros(5),
                                              flags=flags)
            _, Kc, dc, rv, tv, sd_int, _, per_view = res
            cam = CameraModel(Kc, dc.ravel(), width, height, rv[0].ravel(), tv[0].ravel())
            err = pose.reprojection(cam, corners)
            thresh = max(3.0 * 1.4826 * np.median(err[keep]) * 1.2, 0.5)
            new_keep = err < thresh
            if np.array_equal(new_keep, keep) or new_keep.sum() < 24:
                break
            keep = new_keep
        sigma_f = _focal_profile_sigma(o, i, (width, height), Kc, flags)
        f_c = float(Kc[0, 0])
        plausible = 0.25 * max(width, height) < f_c < 4.0 * max(width, height)
        if plausible and np.isfinite(sigma_f) and sigma_f < 0.25 * f_c:
            return Kc, dc.ravel(), sigma_f
    except cv2.error:
        pass
    return None


def _guessed_focal(corners: CornerSet, width: int, height: int):
    """``(K, dist, sigma_f)`` with f guessed (a 70 degree horizontal field of view, 40 %
    sigma) and everything else calibrated: the tags fix the floor-to-image mapping."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    f = 0.714 * max(width, height)
    K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1]])
    dist = np.zeros(5)
    try:
        fixed, _ = refit_with_focal(corners, K, width, height, f)
        K, dist = fixed.camera_matrix, fixed.distortion
    except cv2.error:
        pass
    return K, dist, 0.4 * f


def rectify_without_camera(
    corners: CornerSet, width: int, height: int, source: str = "video",
    leave_one_out: bool = True,
) -> Rectification:
    """Calibrate intrinsics from the planar tag corners, then solve the pose.

    Falls back to a guessed focal length (method ``homography``, with a warning) when
    calibration fails or the corners are too few (fewer than 6 tags).
    """
    _check_enough(corners, source)
    warnings: list[str] = []
    ntags = len(np.unique(corners.tag_ids))
    calibrated = _calibrate(corners, width, height) if ntags >= 6 else None
    if calibrated is None:
        # The tags fix the floor-to-image mapping but not the focal length (a view too
        # close to straight down, or too few tags): keep the mapping, guess f, and say what
        # that costs.
        warnings.append(
            "the tags do not determine the focal length (view nearly straight down, or too "
            "few tags): it is self-calibrated from the ball's flights, and the camera height, "
            "the ball's heights and its parallax depend on it; a camera file "
            "(docs/calibration.md, then --camera) measures it")
        K, dist, sigma_f = _guessed_focal(corners, width, height)
        method = RectificationMethod.HOMOGRAPHY
    else:
        K, dist, sigma_f = calibrated
        method = RectificationMethod.CALIBRATED
        if sigma_f > 0.05 * K[0, 0]:
            warnings.append(
                f"the tags fix the focal length only to {100 * sigma_f / K[0, 0]:.0f}% "
                "(the view is nearly fronto-parallel): it is self-calibrated from the tags and "
                "the ball's flights together; a camera file (docs/calibration.md, then "
                "--camera) measures it")
    base = rectify_with_camera(
        corners, CameraModel(K, dist, width, height), source, leave_one_out)
    check_lens_model(base.camera, base.corners, source)
    shifted = None
    if np.isfinite(sigma_f) and sigma_f > 0:
        try:
            shifted, _ = refit_with_focal(corners, base.camera.camera_matrix, width, height,
                                          float(base.camera.camera_matrix[0, 0]) + sigma_f)
        except cv2.error:
            shifted = None
    return Rectification(
        base.camera, method, base.pose_covariance, base.corners, base.rms_px, base.rms_mm,
        base.leave_one_out, base.n_outliers, sigma_f, warnings + base.warnings, shifted,
        tag_test=base.tag_test,
    )


def refit_with_focal(corners: CornerSet, K0: NDArray, width: int, height: int,
                     f: float) -> tuple[CameraModel, float]:
    """Recalibrate with the focal length fixed at ``f`` (principal point, distortion, pose
    free, starting from ``K0``'s principal point): the camera and the sum of squared
    corner residuals, px^2."""
    K = np.asarray(K0, dtype=np.float64).copy()
    K[0, 0] = K[1, 1] = f
    o = [corners.floor_m.astype(np.float32).reshape(-1, 1, 3)]
    i = [corners.image_px.astype(np.float32).reshape(-1, 1, 2)]
    rms, Kf, df, rv, tv = cv2.calibrateCamera(o, i, (width, height), K, np.zeros(5),
                                              flags=CALIB_FLAGS | cv2.CALIB_FIX_FOCAL_LENGTH)
    cam = CameraModel(Kf, df.ravel(), width, height, rv[0].ravel(), tv[0].ravel())
    return cam, float(2 * len(corners) * rms**2)


def _focal_profile_sigma(obj, img, size, K, flags) -> float:
    """Standard deviation of the focal length from the profile of the calibration's chi^2.

    OpenCV's ``stdDeviationsIntrinsics`` assume the other parameters are well determined;
    for a nearly fronto-parallel plane the distortion terms trade off against the
    perspective and the focal length is far less certain than it says (on a straight-down
    640x480 view: 21 % off with a claimed 0.003 %). Here f is fixed at a few values around
    the estimate, everything else refitted, and ``chi^2(f) - chi^2_min = (f - f0)^2 / sigma^2``
    fitted, with the corner noise taken from the best fit's residual.
    """
    f0 = float(K[0, 0])
    n = sum(len(p) for p in obj)
    fixed = flags | cv2.CALIB_FIX_FOCAL_LENGTH
    sse = []
    steps = np.array([-0.04, -0.02, 0.0, 0.02, 0.04])
    for d in steps:
        Kf = K.copy()
        Kf[0, 0] = Kf[1, 1] = f0 * (1 + d)
        rms = cv2.calibrateCamera(obj, img, size, Kf, np.zeros(5), flags=fixed)[0]
        sse.append(2 * n * rms**2)
    sse = np.asarray(sse)
    s2 = sse[2] / max(2 * n - 12, 1)
    curvature = np.polyfit(f0 * steps, sse / s2, 2)[0]  # chi^2 = c (f - f0)^2 + ...
    if curvature <= 0:
        return float("inf")
    return float(1.0 / np.sqrt(curvature))


def floor_covariance(rect: Rectification, xy_m: NDArray[np.float64],
                     z_m: float) -> NDArray[np.float64]:
    """(K, 2, 2) covariance of floor points ``xy_m`` (K, 2) from the camera's uncertainty.

    The points are seen at fixed image positions (their projections at height ``z_m``, the
    ball's centre at contact); the pose covariance is mapped to the plane ``z = z_m`` through
    the forward-difference Jacobian of the back-projection by (rvec, tvec), and the focal
    length's uncertainty adds the shift of the points under :attr:`Rectification.
    focal_shift_camera` (f one sigma higher).
    """
    cam = rect.camera
    pts = np.column_stack([xy_m, np.full(len(xy_m), z_m)])
    px = cam.project(pts)
    base = cam.pixels_to_plane(px, z_m)[:, :2]
    pose_vec = np.r_[cam.rvec, cam.tvec]
    jac = np.zeros((len(xy_m), 2, 6))
    for j in range(6):
        d = np.zeros(6)
        step = 1e-6 if j < 3 else 1e-5
        d[j] = step
        c2 = cam.with_pose((pose_vec + d)[:3], (pose_vec + d)[3:])
        jac[:, :, j] = (c2.pixels_to_plane(px, z_m)[:, :2] - base) / step
    cov = np.einsum("kij,jl,kml->kim", jac, rect.pose_covariance, jac)
    if rect.focal_shift_camera is not None and rect.lens_shift is None:
        d = rect.focal_shift_camera.pixels_to_plane(px, z_m)[:, :2] - base
        cov = cov + np.einsum("ki,kj->kij", d, d)
    return cov


def rectify_tags(tags: TagDetections, spec: GridSpec, camera_in: CameraModel | None,
                 width: int, height: int, video: str,
                 leave_one_out: bool = True,
                 grid_source: str | None = None) -> tuple[CornerSet, Rectification]:
    """The camera from one frame's detected tags.

    Parameters
    ----------
    tags : hitme.tags.TagDetections
        The frame's tags (grid.json corner order, docs/formats.md).
    spec : GridSpec
        The grid the tags belong to (their floor corners).
    camera_in : CameraModel, optional
        Known intrinsics: the pose is solved by PnP. Without, the intrinsics are calibrated
        from the tag corners (:func:`rectify_without_camera`).
    width, height : int
        The image size.
    video : str
        Names the footage in error messages.
    leave_one_out : bool
        Also compute the leave-one-tag-out residuals (a tag predicted from the others).
    grid_source : str, optional
        Names the grid file in errors about it (default: ``video``).

    Returns
    -------
    corners : CornerSet
        The tag corners matched to their floor coordinates.
    rectification : Rectification

    Raises
    ------
    RectificationError
        Tag ids not in the grid, too few corners, a pose that cannot be solved.
    InputError
        grid.json's corner order disagrees with the detected tags' own orientation.
    """
    grid_ids, grid_corners = spec.tag_corners_m()
    matched = match_corners(tags.ids, tags.corners_px, grid_ids, grid_corners, video)
    check_tag_orientation(tags.ids, matched.floor_m[:, :2].reshape(-1, 4, 2),
                          tags.corners_px, grid_source or video)
    if camera_in is not None:
        return matched, rectify_with_camera(matched, camera_in, video, leave_one_out)
    return matched, rectify_without_camera(matched, width, height, video, leave_one_out)

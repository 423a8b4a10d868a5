r"""From tag corners to the overhead camera's model: pose, intrinsics, residuals, drift.

The grid's tags give point pairs: the floor position of each outer border corner (grid.json,
frame G, :math:`z = 0`) and where it appears in the image (:mod:`hitme.tags`, OpenCV pixel
convention). Three ways to turn them into a camera:

``pnp`` (``--camera`` given)
    Intrinsics and distortion are known; the pose :math:`(R, t)` with :math:`X_{cv} = R X_g + t`
    is solved over all corners (RANSAC, then Levenberg-Marquardt on the inliers, then a
    3-sigma trim). Its covariance is :math:`\hat\sigma^2 (J^T J)^{-1}`.
``calibrated`` (no camera file)
    ``cv2.calibrateCamera`` on the planar corners: one focal length (square pixels), the
    principal point at the image centre, ``k1, k2`` radial distortion, no tangential
    distortion. A single static view of a plane fixes the focal length only through its
    perspective, so a near-overhead camera gets a focal length with a real uncertainty;
    it is reported (``sigma_f_px``) and enters the bounce error bars through the pose.
``homography`` (fallback)
    When calibration fails, a plane-to-image homography alone, with a warning: it maps
    floor points exactly but knows nothing about heights, so a ball centre D/2 above the
    floor is misplaced by the parallax :math:`(D/2)\,|X - C_{xy}| / C_z` (4 cm at 2 m from
    the nadir of a camera 4 m up).

Residuals are reported in pixels and in millimetres on the floor, for all corners and for
each tag left out of the fit and predicted from the others (leave-one-tag-out).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from annotate.errors import CameraMovedError, RectificationError
from hitme.camera import CameraModel
from hitme.gridfile import GridSpec
from hitme.tags import TagDetections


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
        Their corners, DESIGN.md order (TL, TR, BR, BL), OpenCV pixel convention.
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

    Both point sets are centred and scaled to unit RMS distance before the SVD
    (Hartley normalisation), then un-normalised; ``H[2, 2] = 1``.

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


CALIB_FLAGS = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_FIX_K3
"""calibrateCamera flags: one focal length, principal point, k1 k2 p1 p2."""


@dataclass(frozen=True)
class Rectification:
    """The overhead camera as the tags determine it.

    Attributes
    ----------
    camera : CameraModel
        Intrinsics, distortion and pose (G -> CV).
    method : str
        ``pnp``, ``calibrated`` or ``homography``.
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
    method: str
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

    def summary(self) -> dict:
        loo = [d["rms_px"] for d in self.leave_one_out]
        loo_mm = [d["rms_mm"] for d in self.leave_one_out]
        c = self.camera
        return {
            "method": self.method,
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
            "warnings": list(self.warnings),
        }


def _floor_error_mm(camera: CameraModel, corners: CornerSet) -> NDArray[np.float64]:
    """Per corner: distance on the floor between the back-projected image corner and truth, mm."""
    back = camera.pixels_to_plane(corners.image_px, 0.0)
    return 1e3 * np.linalg.norm(back[:, :2] - corners.floor_m[:, :2], axis=1)


def _reprojection(camera: CameraModel, corners: CornerSet) -> NDArray[np.float64]:
    return np.linalg.norm(camera.project(corners.floor_m) - corners.image_px, axis=1)


def _solve_pose(K, dist, corners: CornerSet, guess=None):
    obj = corners.floor_m.reshape(-1, 1, 3)
    img = corners.image_px.reshape(-1, 1, 2)
    if guess is None:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise RectificationError("cv2.solvePnP failed on the tag corners")
    else:
        rvec, tvec = (np.asarray(g, dtype=np.float64).reshape(3, 1).copy() for g in guess)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    return rvec.ravel(), tvec.ravel()


def _pose_covariance(K, dist, corners: CornerSet, rvec, tvec) -> NDArray[np.float64]:
    proj, J = cv2.projectPoints(corners.floor_m.reshape(-1, 1, 3), rvec, tvec, K, dist)
    r = (proj.reshape(-1, 2) - corners.image_px).ravel()
    Jp = J[:, :6]
    dof = max(len(r) - 6, 1)
    s2 = float(r @ r) / dof
    return s2 * np.linalg.inv(Jp.T @ Jp)


def _trimmed_pose(K, dist, corners: CornerSet, source: str):
    """RANSAC, LM refinement and iterative 3-sigma trimming; returns (rvec, tvec, inlier mask)."""
    obj = corners.floor_m.reshape(-1, 1, 3)
    img = corners.image_px.reshape(-1, 1, 2)
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        obj, img, K, dist, reprojectionError=4.0, iterationsCount=200, confidence=0.999,
        flags=cv2.SOLVEPNP_IPPE if len(corners) >= 4 else cv2.SOLVEPNP_ITERATIVE,
    )
    keep = np.zeros(len(corners), dtype=bool)
    if ok and inl is not None and len(inl) >= 4:
        keep[inl.ravel()] = True
        guess = (rvec, tvec)
    else:
        keep[:] = True
        guess = None
    for _ in range(5):
        if keep.sum() < 4:
            raise RectificationError("fewer than 4 tag corners agree on one camera pose", source)
        rvec, tvec = _solve_pose(K, dist, corners.subset(keep), guess)
        guess = (rvec, tvec)
        cam = CameraModel(K, dist, 1, 1, rvec, tvec)
        err = _reprojection(cam, corners)
        med = np.median(err[keep])
        thresh = max(3.0 * 1.4826 * med * 1.2, 0.5)
        new_keep = err < thresh
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    return rvec, tvec, keep


def _leave_one_out(K, dist, corners: CornerSet, rvec, tvec, width, height) -> list[dict]:
    out = []
    tags = np.unique(corners.tag_ids)
    if len(tags) < 3:
        return out
    for tag in tags:
        held = corners.tag_ids == tag
        rv, tv = _solve_pose(K, dist, corners.subset(~held), (rvec, tvec))
        cam = CameraModel(K, dist, width, height, rv, tv)
        part = corners.subset(held)
        out.append({
            "id": int(tag),
            "rms_px": float(np.sqrt(np.mean(_reprojection(cam, part) ** 2))),
            "rms_mm": float(np.sqrt(np.mean(_floor_error_mm(cam, part) ** 2))),
        })
    return out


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
    K, dist = camera.camera_matrix, camera.distortion
    rvec, tvec, keep = _trimmed_pose(K, dist, corners, source)
    inl = corners.subset(keep)
    cam = CameraModel(K, dist, camera.width, camera.height, rvec, tvec)
    loo = _leave_one_out(K, dist, inl, rvec, tvec, camera.width, camera.height) \
        if leave_one_out else []
    return Rectification(
        cam, "pnp", _pose_covariance(K, dist, inl, rvec, tvec), inl,
        float(np.sqrt(np.mean(_reprojection(cam, inl) ** 2))),
        float(np.sqrt(np.mean(_floor_error_mm(cam, inl) ** 2))),
        loo, int((~keep).sum()),
    )


def rectify_without_camera(
    corners: CornerSet, width: int, height: int, source: str = "video",
    leave_one_out: bool = True,
) -> Rectification:
    """Calibrate intrinsics from the planar tag corners, then solve the pose.

    Falls back to a homography-only camera (with a warning) when calibration fails or the
    corners are too few (fewer than 6 tags).
    """
    _check_enough(corners, source)
    warnings: list[str] = []
    ntags = len(np.unique(corners.tag_ids))
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    obj = [corners.floor_m.astype(np.float32).reshape(-1, 1, 3)]
    img = [corners.image_px.astype(np.float32).reshape(-1, 1, 2)]
    K = None
    sigma_f = float("nan")
    flags = CALIB_FLAGS
    if ntags >= 6:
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
                err = _reprojection(cam, corners)
                thresh = max(3.0 * 1.4826 * np.median(err[keep]) * 1.2, 0.5)
                new_keep = err < thresh
                if np.array_equal(new_keep, keep) or new_keep.sum() < 24:
                    break
                keep = new_keep
            sigma_f = _focal_profile_sigma(o, i, (width, height), Kc, flags)
            f_c = float(Kc[0, 0])
            plausible = 0.25 * max(width, height) < f_c < 4.0 * max(width, height)
            if plausible and np.isfinite(sigma_f) and sigma_f < 0.25 * f_c:
                K = Kc
                dist = dc.ravel()
        except cv2.error:
            K = None
    if K is None:
        # The tags fix the floor-to-image mapping but not the focal length (a view too
        # close to straight down, or too few tags): keep the mapping, guess f (a 70 degree
        # horizontal field of view) with a 40 % sigma, and say what that costs.
        warnings.append(
            "the tags do not determine the focal length (view nearly straight down, or too "
            "few tags): the camera height is guessed, so the ball's heights and its parallax "
            "(the centre is D/2 above the floor) are uncertain; bounce points can be off by "
            "centimetres; pass --camera")
        f = 0.714 * max(width, height)
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1]])
        dist = np.zeros(5)
        try:
            fixed = _refit_with_focal(corners, None, flags, width, height, f, K)
            K, dist = fixed.camera_matrix, fixed.distortion
        except cv2.error:
            pass
        sigma_f = 0.4 * f
        method = "homography"
    else:
        method = "calibrated"
        if sigma_f > 0.05 * K[0, 0]:
            warnings.append(
                f"the tags fix the focal length only to {100 * sigma_f / K[0, 0]:.0f}% "
                "(the view is nearly fronto-parallel); pass --camera for better bounce points")
    base = rectify_with_camera(
        corners, CameraModel(K, dist, width, height), source, leave_one_out)
    shifted = None
    if np.isfinite(sigma_f) and sigma_f > 0:
        try:
            shifted = _refit_with_focal(corners, base, flags, width, height,
                                        float(base.camera.camera_matrix[0, 0]) + sigma_f)
        except cv2.error:
            shifted = None
    return Rectification(
        base.camera, method, base.pose_covariance, base.corners, base.rms_px, base.rms_mm,
        base.leave_one_out, base.n_outliers, sigma_f, warnings, shifted,
    )


def _refit_with_focal(corners: CornerSet, base: Rectification | None, flags, width, height,
                      f: float, K0: NDArray | None = None) -> CameraModel:
    """Recalibrate with the focal length fixed at ``f`` (principal point, distortion, pose free)."""
    K = (base.camera.camera_matrix if base is not None else K0).copy()
    K[0, 0] = K[1, 1] = f
    o = [corners.floor_m.astype(np.float32).reshape(-1, 1, 3)]
    i = [corners.image_px.astype(np.float32).reshape(-1, 1, 2)]
    _, Kf, df, rv, tv = cv2.calibrateCamera(o, i, (width, height), K, np.zeros(5),
                                            flags=flags | cv2.CALIB_FIX_FOCAL_LENGTH)
    return CameraModel(Kf, df.ravel(), width, height, rv[0].ravel(), tv[0].ravel())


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


class DriftMonitor:
    """Re-measure the tags every few seconds and fail when the camera moved.

    The tags found on the first keyframe are the reference. On each later keyframe a patch
    around each of up to ``max_tags`` tags (spread over the image) is located again by phase
    correlation against the reference frame (sub-pixel, ~0.05 px on rendered footage); the
    keyframe's drift is the median of the tags' shifts, so a tag covered by the ball or the
    thrower does not count. Millimetres follow from the tags' size in the image.

    Parameters
    ----------
    ref_y : ndarray (H, W) uint8
        The reference keyframe's luma.
    corners_px : ndarray (N, 4, 2)
        Its tag corners.
    max_drift_px : float
    mm_per_px : float
    """

    def __init__(self, t_s: float, ref_y: NDArray[np.uint8], corners_px: NDArray[np.float64],
                 max_drift_px: float, mm_per_px: float, max_tags: int = 12,
                 source: str = "video") -> None:
        self.max_drift_px = max_drift_px
        self.mm_per_px = mm_per_px
        self.source = source
        h, w = ref_y.shape
        boxes = []
        for c in np.asarray(corners_px, dtype=np.float64):
            lo, hi = c.min(axis=0), c.max(axis=0)
            side = int(2 ** np.ceil(np.log2(max(hi - lo).max() * 1.5 + 8)))
            cx, cy = (lo + hi) / 2
            x0, y0 = int(round(cx)) - side // 2, int(round(cy)) - side // 2
            if x0 >= 0 and y0 >= 0 and x0 + side <= w and y0 + side <= h:
                boxes.append((x0, y0, side))
        if len(boxes) > max_tags:
            # spread: take tags evenly along the order of their position
            order = np.lexsort(([b[0] for b in boxes], [b[1] for b in boxes]))
            boxes = [boxes[i] for i in order[np.linspace(0, len(boxes) - 1, max_tags).astype(int)]]
        self.boxes = boxes
        self.ref = [ref_y[y0:y0 + s, x0:x0 + s].astype(np.float32) for x0, y0, s in boxes]
        self.windows = {s: cv2.createHanningWindow((s, s), cv2.CV_32F) for _, _, s in boxes}
        self.per_keyframe = [{"t_s": t_s, "tags": len(boxes), "drift_px": 0.0}]

    def measure(self, t_s: float, y: NDArray[np.uint8]) -> float:
        """Drift of keyframe ``y`` against the reference, px; raises CameraMovedError."""
        shifts = []
        for (x0, y0, s), ref in zip(self.boxes, self.ref, strict=True):
            cur = y[y0:y0 + s, x0:x0 + s].astype(np.float32)
            (dx, dy), response = cv2.phaseCorrelate(ref, cur, self.windows[s])
            if response > 0.2:
                shifts.append(float(np.hypot(dx, dy)))
        drift = float(np.median(shifts)) if len(shifts) >= max(1, len(self.boxes) // 3) \
            else float("inf")
        self.per_keyframe.append({"t_s": t_s, "tags": len(shifts), "drift_px": drift})
        if drift > self.max_drift_px:
            what = (f"tags shifted by {drift:.1f} px ({drift * self.mm_per_px:.1f} mm)"
                    if np.isfinite(drift) else "the tags are no longer where they were")
            raise CameraMovedError(
                f"the camera moved: {what} at t = {t_s:.2f} s (tolerance "
                f"{self.max_drift_px:g} px); annotate each static segment separately",
                self.source,
            )
        return drift

    def summary(self) -> dict:
        d = [k["drift_px"] for k in self.per_keyframe]
        mx = float(max(d)) if d else 0.0
        return {"keyframes": len(self.per_keyframe), "max_px": mx,
                "max_mm": mx * self.mm_per_px, "per_keyframe": self.per_keyframe}


def rectify_tags(tags: TagDetections, spec: GridSpec, camera_in: CameraModel | None,
                 width: int, height: int, video: str,
                 leave_one_out: bool = True) -> tuple[CornerSet, Rectification]:
    """The camera from one frame's detected tags.

    Parameters
    ----------
    tags : hitme.tags.TagDetections
        The frame's tags (DESIGN.md corner order).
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

    Returns
    -------
    corners : CornerSet
        The tag corners matched to their floor coordinates.
    rectification : Rectification

    Raises
    ------
    RectificationError
        Tag ids not in the grid, too few corners, a pose that cannot be solved.
    """
    grid_ids, grid_corners = spec.tag_corners_m()
    matched = match_corners(tags.ids, tags.corners_px, grid_ids, grid_corners, video)
    if camera_in is not None:
        return matched, rectify_with_camera(matched, camera_in, video, leave_one_out)
    return matched, rectify_without_camera(matched, width, height, video, leave_one_out)

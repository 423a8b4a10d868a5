r"""The pose of a camera of known intrinsics from tag corners (PnP), its covariance, and
the residuals that say how well it fits.

The pose :math:`(R, t)`, :math:`X_{cv} = R X_g + t`, is solved over all corners by
``cv2.solvePnPRansac`` then :func:`hitme.pose.plane_pose` (IPPE, Levenberg-Marquardt), with
iterative 3-sigma trimming of outlier corners (:func:`trimmed_pose`); its covariance is
:math:`\hat\sigma^2 (J^T J)^{-1}` (:func:`hitme.pose.pose_covariance`). Each tag left out of the fit
and predicted from the others gives the leave-one-tag-out residuals.
"""

# OpenCV's symbols: K camera matrix, J Jacobian (STYLE.md 6).
# ruff: noqa: N803, N806

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from annotate.corners import CornerSet
from annotate.errors import RectificationError
from hitme.camera import CameraModel
from hitme.lens import FISHEYE, PINHOLE, undistort_points
from hitme.pose import plane_pose
from hitme.pose import pose_covariance as covariance_of_pose


def floor_error_mm(camera: CameraModel, corners: CornerSet) -> NDArray[np.float64]:
    """Per corner: distance on the floor between the back-projected image corner and truth, mm."""
    back = camera.pixels_to_plane(corners.image_px, 0.0)
    return 1e3 * np.linalg.norm(back[:, :2] - corners.floor_m[:, :2], axis=1)


def reprojection(camera: CameraModel, corners: CornerSet) -> NDArray[np.float64]:
    return np.linalg.norm(camera.project(corners.floor_m) - corners.image_px, axis=1)


def solve_pose(K, dist, corners: CornerSet, guess=None, model: str = PINHOLE):
    """The pose from the tag corners (:func:`hitme.pose.plane_pose`); refused when unsolvable."""
    pose = plane_pose(K, dist, corners.floor_m, corners.image_px, guess, model)
    if pose is None:
        raise RectificationError("cv2.solvePnP failed on the tag corners")
    return pose


def pose_covariance(K, dist, corners: CornerSet, rvec, tvec,
                    model: str = PINHOLE) -> NDArray[np.float64]:
    """The pose's covariance from the tag corners (:func:`hitme.pose.pose_covariance`)."""
    return covariance_of_pose(K, dist, corners.floor_m, corners.image_px, rvec, tvec, model)


def trimmed_pose(K, dist, corners: CornerSet, source: str, model: str = PINHOLE):
    """RANSAC, LM refinement and iterative 3-sigma trimming; returns (rvec, tvec, inlier mask).

    Through a fisheye lens RANSAC runs on the undistorted normalised corners (K = I)."""
    obj = corners.floor_m.reshape(-1, 1, 3)
    img = corners.image_px.reshape(-1, 1, 2)
    Kr, dr, limit = K, dist, 4.0
    if model == FISHEYE:
        img = undistort_points(img, K, dist, FISHEYE).reshape(-1, 1, 2)
        Kr, dr, limit = np.eye(3), None, 4.0 / K[0, 0]
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        obj, img, Kr, dr, reprojectionError=limit, iterationsCount=200, confidence=0.999,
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
        rvec, tvec = solve_pose(K, dist, corners.subset(keep), guess, model)
        guess = (rvec, tvec)
        cam = CameraModel(K, dist, 1, 1, rvec, tvec, model=model)
        err = reprojection(cam, corners)
        med = np.median(err[keep])
        thresh = max(3.0 * 1.4826 * med * 1.2, 0.5)
        new_keep = err < thresh
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    return rvec, tvec, keep


def leave_one_out_residuals(K, dist, corners: CornerSet, rvec, tvec, width, height,
                            model: str = PINHOLE) -> list[dict]:
    """Per tag, predicted by the pose of all the other tags: ``id``, ``rms_px``, ``rms_mm``,
    ``offset_px`` (mean of detected minus predicted corners, image) and ``offset_mm`` (mean
    of the back-projected minus the file's corners, floor: where the tag lies against where
    grid.json puts it)."""
    out = []
    tags = np.unique(corners.tag_ids)
    if len(tags) < 3:
        return out
    for tag in tags:
        held = corners.tag_ids == tag
        rv, tv = solve_pose(K, dist, corners.subset(~held), (rvec, tvec), model)
        cam = CameraModel(K, dist, width, height, rv, tv, model=model)
        part = corners.subset(held)
        back = cam.pixels_to_plane(part.image_px, 0.0)[:, :2]
        out.append({
            "id": int(tag),
            "rms_px": float(np.sqrt(np.mean(reprojection(cam, part) ** 2))),
            "rms_mm": float(np.sqrt(np.mean(floor_error_mm(cam, part) ** 2))),
            "offset_px": (part.image_px - cam.project(part.floor_m)).mean(axis=0).tolist(),
            "offset_mm": (1e3 * (back - part.floor_m[:, :2]).mean(axis=0)).tolist(),
        })
    return out


def detection_sigma_px(camera: CameraModel, corners: CornerSet) -> tuple[float, int]:
    """The corner detection noise (px, per coordinate) and its degrees of freedom.

    Measured inside the tags, where a badly laid grid cannot reach: each tag's reprojection
    residuals less their own mean (a tag moved on the floor moves its four corners alike),
    6 of each tag's 8 coordinates left.
    """
    res = corners.image_px - camera.project(corners.floor_m)
    ids = corners.tag_ids
    uniq, inv = np.unique(ids, return_inverse=True)
    counts = np.bincount(inv)
    means = np.stack([np.bincount(inv, res[:, k]) / counts for k in range(2)], axis=1)
    dof = int(2 * (len(ids) - len(uniq)))
    if dof <= 0:
        return float("nan"), 0
    return float(np.sqrt(np.sum((res - means[inv]) ** 2) / dof)), dof

r"""The robot camera's pose on the floor grid from one image of the tags (for
``report compare --camera``).

The tags the image shows are matched by id to their corners in ``grid.json``
(:func:`annotate.corners.match_corners`) and the pose :math:`X_{cv} = R X_g + t` is solved
with the camera's calibrated intrinsics by RANSAC, Levenberg-Marquardt and 3-σ trimming of
corners (:func:`annotate.pose.trimmed_pose`, the overhead camera's own solver); its
covariance is :math:`\hat\sigma^2 (J^T J)^{-1}` (:func:`annotate.pose.pose_covariance`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from hitme.camera import CameraModel
from track.errors import CalibrationError

MIN_TAGS = 2


@dataclass(frozen=True)
class GridPose:
    """A camera posed on the grid from one image.

    Attributes
    ----------
    camera : CameraModel
        The input camera with ``rvec``/``tvec`` set (G -> CV).
    tags : int
        Tags used.
    corners : int
        Corners kept after trimming (of ``4 * tags``).
    rms_px : float
        RMS reprojection error of the kept corners.
    centre_sigma_m : ndarray, shape (3,)
        σ of the camera's centre on G (x, y, z), metres, from the pose's covariance.
    """

    camera: CameraModel
    tags: int
    corners: int
    rms_px: float
    centre_sigma_m: NDArray[np.float64]


def _centre_sigma(cam: CameraModel, cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """σ of C = -R^T t, by finite differences of C over (rvec, tvec)."""
    import cv2

    def centre(p):
        return -cv2.Rodrigues(p[:3])[0].T @ p[3:]

    p0 = np.concatenate([cam.rvec, cam.tvec])
    J = np.empty((3, 6))  # noqa: N806 (Jacobian)
    for i in range(6):
        h = np.zeros(6)
        h[i] = 1e-7
        J[:, i] = (centre(p0 + h) - centre(p0 - h)) / 2e-7
    return np.sqrt(np.diag(J @ cov @ J.T))


def pose_from_grid(gray: NDArray[np.uint8], grid_path: str | os.PathLike, camera: CameraModel,
                   source: str = "image") -> GridPose:
    """Solve the camera's pose on the grid from the tags one grey image shows.

    Raises
    ------
    CalibrationError
        Fewer than :data:`MIN_TAGS` tags found, or no consistent pose.
    """
    from annotate.corners import match_corners
    from annotate.errors import AnnotateError
    from annotate.pose import pose_covariance, reprojection, trimmed_pose
    from hitme.gridfile import load_grid
    from hitme.tags import detect_tags

    spec = load_grid(grid_path)
    ids, corners_m = spec.tag_corners_m()
    found = detect_tags(gray, spec.family, expected_ids=ids)
    if len(found) < MIN_TAGS:
        raise CalibrationError(f"{len(found)} tag(s) of {grid_path} found; need at least "
                               f"{MIN_TAGS} in view to place the camera", source)
    K, dist = camera.camera_matrix, camera.distortion  # noqa: N806 (OpenCV's symbols)
    try:
        corners = match_corners(found.ids, found.corners_px, ids, corners_m, source)
        rvec, tvec, keep = trimmed_pose(K, dist, corners, source, camera.model)
    except AnnotateError as exc:
        raise CalibrationError(exc.message, exc.source) from None
    posed = replace(camera, rvec=rvec, tvec=tvec)
    kept = corners.subset(keep)
    err = reprojection(posed, kept)
    cov = pose_covariance(K, dist, kept, rvec, tvec, camera.model)
    return GridPose(posed, len(found), int(keep.sum()), float(np.sqrt(np.mean(err ** 2))),
                    _centre_sigma(posed, cov))

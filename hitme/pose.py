r"""The pose of a camera of known intrinsics from points on the floor plane (PnP).

One home for the solve that the overhead camera (``annotate``), the survey of a laid grid
(``grid survey``) and the robot camera (``track pose``) share: the pose :math:`(R, t)`,
:math:`X_{cv} = R X_g + t`, from points with :math:`z = 0` is started by OpenCV's planar IPPE
solution (Collins & Bartoli [1]_; the general iterative solver when IPPE fails) and refined
by Levenberg-Marquardt on the reprojection error (``cv2.solvePnPRefineLM``). Its covariance
is :math:`\hat\sigma^2 (J^T J)^{-1}` with :math:`\hat\sigma^2` the residuals' variance.

Through a fisheye lens (:mod:`hitme.lens`) the image points are first undistorted to
normalised coordinates and the same solve runs with :math:`K = I` and no distortion; a few
Gauss-Newton steps on the pixels' reprojection error (``cv2.fisheye.projectPoints``'
Jacobian) then weigh every point as the pinhole solve does.

References
----------
.. [1] T. Collins and A. Bartoli, "Infinitesimal plane-based pose estimation",
   *International Journal of Computer Vision* 109(3), 252-286, 2014.
"""

# OpenCV's symbols: K camera matrix, J Jacobian (STYLE.md 6).
# ruff: noqa: N803, N806

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.lens import FISHEYE, PINHOLE, project_points, undistort_points

_GAUSS_NEWTON_STEPS = 5


def plane_pose(K: ArrayLike, dist: ArrayLike | None, object_m: ArrayLike, image_px: ArrayLike,
               guess: tuple[ArrayLike, ArrayLike] | None = None, model: str = PINHOLE,
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Solve the camera's pose from floor points and where they were seen.

    Parameters
    ----------
    K, dist
        The camera matrix and OpenCV distortion coefficients of the lens ``model``.
    object_m : array_like, shape (N, 3)
        The points on the floor, metres (z = 0 for IPPE's start), N >= 4.
    image_px : array_like, shape (N, 2)
        Where they were seen, pixels.
    guess : (rvec, tvec), optional
        A starting pose; without it the pose starts from IPPE, or from the iterative solver
        when IPPE fails.
    model : str
        The lens model, :data:`hitme.lens.LENS_MODELS`.

    Returns
    -------
    (rvec, tvec) or None
        The refined pose (each shape (3,)), or None when neither solver finds one.
    """
    obj = np.asarray(object_m, dtype=np.float64).reshape(-1, 1, 3)
    img = np.asarray(image_px, dtype=np.float64).reshape(-1, 1, 2)
    K = np.asarray(K, dtype=np.float64)
    if model == FISHEYE:
        return _fisheye_pose(K, dist, obj, img, guess)
    if guess is None:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            return None
    else:
        rvec, tvec = (np.asarray(g, dtype=np.float64).reshape(3, 1).copy() for g in guess)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    return rvec.ravel(), tvec.ravel()


def _fisheye_pose(K, dist, obj, img, guess):
    """:func:`plane_pose` through a fisheye lens: the pinhole solve on the undistorted
    normalised points (K = I, no distortion), then Gauss-Newton on the pixels."""
    norm = undistort_points(img, K, dist, FISHEYE)
    pose = plane_pose(np.eye(3), np.zeros(5), obj, norm, guess)
    if pose is None:
        return None
    x = np.concatenate(pose)
    target = img.reshape(-1)
    for _ in range(_GAUSS_NEWTON_STEPS):
        px, J = project_points(obj, x[:3], x[3:], K, dist, FISHEYE)
        J = J.reshape(-1, 6)
        step, *_ = np.linalg.lstsq(J, target - px.reshape(-1), rcond=None)
        x = x + step
        if np.abs(step).max() < 1e-12:
            break
    return x[:3].copy(), x[3:].copy()


def pose_covariance(K: ArrayLike, dist: ArrayLike | None, object_m: ArrayLike,
                    image_px: ArrayLike, rvec: ArrayLike, tvec: ArrayLike,
                    model: str = PINHOLE) -> NDArray[np.float64]:
    r"""The pose's covariance :math:`\hat\sigma^2 (J^T J)^{-1}`, shape (6, 6), (rvec, tvec).

    :math:`J` is OpenCV's analytic Jacobian of the projections with respect to the pose and
    :math:`\hat\sigma^2` the residuals' variance with 6 degrees of freedom removed.
    """
    proj, J = project_points(object_m, rvec, tvec, K, dist, model)
    r = (proj - np.asarray(image_px, dtype=np.float64).reshape(-1, 2)).ravel()
    Jp = J.reshape(-1, 6)
    dof = max(len(r) - 6, 1)
    return float(r @ r) / dof * np.linalg.inv(Jp.T @ Jp)

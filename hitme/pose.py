r"""The pose of a camera of known intrinsics from points on the floor plane (PnP).

One home for the solve that the overhead camera (``annotate``), the survey of a laid grid
(``grid survey``) and the robot camera (``track pose``) share: the pose :math:`(R, t)`,
:math:`X_{cv} = R X_g + t`, from points with :math:`z = 0` is started by OpenCV's planar IPPE
solution (Collins & Bartoli [1]_; the general iterative solver when IPPE fails) and refined
by Levenberg-Marquardt on the reprojection error (``cv2.solvePnPRefineLM``). Its covariance
is :math:`\hat\sigma^2 (J^T J)^{-1}` with :math:`\hat\sigma^2` the residuals' variance.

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


def plane_pose(K: ArrayLike, dist: ArrayLike | None, object_m: ArrayLike, image_px: ArrayLike,
               guess: tuple[ArrayLike, ArrayLike] | None = None,
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Solve the camera's pose from floor points and where they were seen.

    Parameters
    ----------
    K, dist
        The camera matrix and OpenCV distortion coefficients.
    object_m : array_like, shape (N, 3)
        The points on the floor, metres (z = 0 for IPPE's start), N >= 4.
    image_px : array_like, shape (N, 2)
        Where they were seen, pixels.
    guess : (rvec, tvec), optional
        A starting pose; without it the pose starts from IPPE, or from the iterative solver
        when IPPE fails.

    Returns
    -------
    (rvec, tvec) or None
        The refined pose (each shape (3,)), or None when neither solver finds one.
    """
    obj = np.asarray(object_m, dtype=np.float64).reshape(-1, 1, 3)
    img = np.asarray(image_px, dtype=np.float64).reshape(-1, 1, 2)
    K = np.asarray(K, dtype=np.float64)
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


def pose_covariance(K: ArrayLike, dist: ArrayLike | None, object_m: ArrayLike,
                    image_px: ArrayLike, rvec: ArrayLike, tvec: ArrayLike) -> NDArray[np.float64]:
    r"""The pose's covariance :math:`\hat\sigma^2 (J^T J)^{-1}`, shape (6, 6), (rvec, tvec).

    :math:`J` is OpenCV's analytic Jacobian of the projections with respect to the pose and
    :math:`\hat\sigma^2` the residuals' variance with 6 degrees of freedom removed.
    """
    obj = np.asarray(object_m, dtype=np.float64).reshape(-1, 1, 3)
    proj, J = cv2.projectPoints(obj, np.asarray(rvec, dtype=np.float64),
                                np.asarray(tvec, dtype=np.float64),
                                np.asarray(K, dtype=np.float64), dist)
    r = (proj.reshape(-1, 2) - np.asarray(image_px, dtype=np.float64).reshape(-1, 2)).ravel()
    Jp = J[:, :6]
    dof = max(len(r) - 6, 1)
    return float(r @ r) / dof * np.linalg.inv(Jp.T @ Jp)

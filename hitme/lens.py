r"""The lens models: where a ray in the camera frame lands on the image, and back.

One dispatch to OpenCV's two models, used by :class:`hitme.camera.CameraModel` and the
plane-pose solve (:mod:`hitme.pose`):

``pinhole``
    ``cv2.projectPoints`` / ``cv2.undistortPointsIter``: radial, tangential, thin-prism and
    tilt terms (paper eqs. 5-6), 4, 5, 8, 12 or 14 coefficients.
``fisheye``
    ``cv2.fisheye``: the ray at angle :math:`\theta` from the optical axis lands at radius
    :math:`\theta_d = \theta (1 + k_1\theta^2 + k_2\theta^4 + k_3\theta^6 + k_4\theta^8)`
    of the normalised image (Kannala & Brandt [1]_), 4 coefficients.

References
----------
.. [1] J. Kannala and S. S. Brandt, "A generic camera model and calibration method for
   conventional, wide-angle, and fish-eye lenses", *IEEE Transactions on Pattern Analysis
   and Machine Intelligence* 28(8), 1335-1340, 2006.
"""

# OpenCV's symbols: K camera matrix (STYLE.md 6).
# ruff: noqa: N803, N806

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

PINHOLE, FISHEYE = "pinhole", "fisheye"
LENS_MODELS = (PINHOLE, FISHEYE)
"""The lens models' names, as camera files write them (``distortion_model``)."""

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


def check_lens(model: str, distortion: ArrayLike) -> NDArray[np.float64]:
    """The distortion coefficients, checked against the lens model (:data:`LENS_MODELS`).

    Raises
    ------
    ValueError
        An unknown model or a coefficient count the model does not take.

    Examples
    --------
    >>> check_lens("fisheye", [0.1, 0, 0, 0]).tolist()
    [0.1, 0.0, 0.0, 0.0]
    """
    d = np.asarray(distortion, dtype=np.float64).ravel()
    if model not in LENS_MODELS:
        raise ValueError(f"unknown lens model {model!r} (known: {', '.join(LENS_MODELS)})")
    if model == PINHOLE and d.shape not in {(4,), (5,), (8,), (12,), (14,)}:
        raise ValueError(f"distortion must have 4, 5, 8, 12 or 14 coefficients, got {d.shape}")
    if model == FISHEYE and d.shape != (4,):
        raise ValueError(f"the fisheye lens takes 4 distortion coefficients (k1..k4), "
                         f"got {d.shape}")
    return d


def project_points(points: ArrayLike, rvec: ArrayLike, tvec: ArrayLike, K: ArrayLike,
                   dist: ArrayLike | None, model: str = PINHOLE,
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Project points ``(N, 3)`` through a lens: pixels ``(N, 2)`` and d pixel / d pose.

    ``cv2.projectPoints`` (pinhole) or ``cv2.fisheye.projectPoints`` (fisheye), both with
    their analytic Jacobians, of which the pose part is returned, shape ``(N, 2, 6)``, in the
    order ``rvec, tvec`` (with a zero pose, the derivative by ``tvec`` is the derivative by
    the point).
    """
    rvec = np.asarray(rvec, dtype=np.float64)
    tvec = np.asarray(tvec, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if model == FISHEYE:
        obj = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 1, 3)
        px, jac = cv2.fisheye.projectPoints(obj, rvec.reshape(3, 1), tvec.reshape(3, 1), K,
                                            np.asarray(dist, dtype=np.float64).ravel())
        pose = jac[:, 8:14]
    else:
        obj = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        px, jac = cv2.projectPoints(obj, rvec, tvec, K, dist)
        pose = jac[:, :6]
    return px.reshape(-1, 2), pose.reshape(-1, 2, 6)


def undistort_points(pixels: ArrayLike, K: ArrayLike, dist: ArrayLike | None,
                     model: str = PINHOLE) -> NDArray[np.float64]:
    """Distorted pixels ``(N, 2)`` to normalised image coordinates ``(N, 2)`` of a lens.

    Iterated to 1e-14 (``cv2.undistortPointsIter``, ``cv2.fisheye.undistortPoints``): the
    default 5 iterations are too few for wide lenses.
    """
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    K = np.asarray(K, dtype=np.float64)
    eye = np.eye(3)
    if model == FISHEYE:
        und = cv2.fisheye.undistortPoints(px, K, np.asarray(dist, dtype=np.float64).ravel(),
                                          None, eye, eye, _UNDISTORT_CRITERIA)
    # OpenCV 4 exposes the iterative solver as undistortPointsIter; OpenCV 5 folded the
    # criteria into undistortPoints.
    elif hasattr(cv2, "undistortPointsIter"):
        und = cv2.undistortPointsIter(px, K, dist, eye, eye, _UNDISTORT_CRITERIA)
    else:
        und = cv2.undistortPoints(px, K, dist, None, eye, eye, _UNDISTORT_CRITERIA)
    return und.reshape(-1, 2)

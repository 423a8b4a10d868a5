r"""Is the lens within the pinhole model the tags were calibrated with? (no camera file)

Without ``--camera`` the overhead camera is calibrated from the tag corners with a pinhole
and ``k1, k2, p1, p2`` (:mod:`annotate.rectification`). Over the angles a grid spans, most
lenses - even a fisheye - are described by that to the detection noise; a lens that is not
leaves residuals that are a smooth function of the distance from the principal point.
Tags laid off their nominal place (a strip shifted on the floor) also leave residuals, but
strip by strip, not as a function of the image radius: those are
:func:`annotate.rectification.tag_residual_test`'s business, so the two must not be
confused.

:func:`lens_model_test` therefore tests the radial component of each tag's mean residual
:math:`\rho_i` against a smooth polynomial in the image radius :math:`r_i` (an F-test: the
variance the polynomial explains over the variance it leaves, which a randomly laid grid
also leaves), and measures how large that radial pattern is against the detection noise of a
tag's mean, :math:`\sigma_t = \sigma / 2` (:func:`annotate.pose.detection_sigma_px`, measured
inside the tags). A lens fails when both are far beyond chance: its residual pattern is
significant (p below :data:`LENS_P_VALUE`) and more than :data:`LENS_NOISE_RATIO`
:math:`\sigma_t` and :data:`LENS_MIN_MM` on the floor.
"""

# The equations' symbols: T tags, A design matrix, F the F statistic (STYLE.md 6).
# ruff: noqa: N806

from __future__ import annotations

import numpy as np

from annotate import pose
from annotate.corners import CornerSet
from annotate.errors import RectificationError
from hitme.camera import CameraModel

LENS_P_VALUE = 1e-4
"""The F-test's false-alarm rate for a radial residual pattern."""

LENS_NOISE_RATIO = 4.0
"""A radial residual pattern this many tag-mean noise sigmas (rms) is far beyond the noise."""

LENS_MIN_MM = 1.0
"""... and this large on the floor (rms): smaller ones cost less than the ball's own noise."""

RADIAL_DEGREE = 7
"""The polynomial in the image radius (terms r^1 .. r^7) that a lens's pattern follows."""


def lens_model_test(camera: CameraModel, corners: CornerSet) -> dict | None:
    """The radial pattern of the tag residuals after the pinhole self-calibration.

    Parameters
    ----------
    camera : CameraModel
        The calibrated camera, with its pose.
    corners : CornerSet
        The inlier corners it was calibrated from.

    Returns
    -------
    dict or None
        ``F``, ``dof`` (the F-test's two), ``p_value``, ``radial_rms_px`` (the pattern's rms
        over the tags), ``noise_ratio`` (that over the tag-mean noise), ``radial_rms_mm`` and
        ``beyond_model`` (True: the lens is beyond the pinhole model). None with too few tags
        (fewer than 3 per polynomial term).
    """
    from scipy.stats import f as f_dist

    res = corners.image_px - camera.project(corners.floor_m)
    _, inv, cnt = np.unique(corners.tag_ids, return_inverse=True, return_counts=True)
    T, q = len(cnt), RADIAL_DEGREE
    if T < 3 * q:
        return None
    mean = np.stack([np.bincount(inv, res[:, k]) / cnt for k in range(2)], axis=1)
    centre = np.stack([np.bincount(inv, corners.image_px[:, k]) / cnt for k in range(2)], 1)
    d = centre - camera.camera_matrix[:2, 2]
    r = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
    rho = np.sum(mean * d, axis=1) / r
    A = (r / r.max())[:, None] ** np.arange(1, q + 1)
    fit = A @ np.linalg.lstsq(A, rho, rcond=None)[0]
    ess, rss = float(np.sum(fit**2)), float(np.sum((rho - fit) ** 2))
    F = (ess / q) / max(rss / (T - q), 1e-30)
    sigma, _ = pose.detection_sigma_px(camera, corners)
    rms_px = float(np.sqrt(ess / T))
    ratio = rms_px / max(sigma / 2.0, 1e-6)
    rms_mm = rms_px * float(np.median(pose.floor_error_mm(camera, corners) /
                                      np.maximum(np.hypot(*res.T), 1e-9)))
    p = float(f_dist.sf(F, q, T - q))
    return {"F": float(F), "dof": [q, T - q], "p_value": p, "radial_rms_px": rms_px,
            "noise_ratio": float(ratio), "radial_rms_mm": rms_mm,
            "beyond_model": bool(p < LENS_P_VALUE and ratio > LENS_NOISE_RATIO
                                 and rms_mm > LENS_MIN_MM)}


def check_lens_model(camera: CameraModel, corners: CornerSet, source: str) -> dict | None:
    """:func:`lens_model_test`, refusing a lens beyond the pinhole model (RectificationError)."""
    test = lens_model_test(camera, corners)
    if test is not None and test["beyond_model"]:
        raise RectificationError(
            f"the lens is beyond the pinhole model the tags can calibrate (their residuals "
            f"follow the image radius, {test['radial_rms_px']:.2f} px rms = "
            f"{test['noise_ratio']:.0f} x the detection noise, about "
            f"{test['radial_rms_mm']:.1f} mm on the floor; F-test p {test['p_value']:.1g}): "
            "calibrate the camera (`annotate calibrate`, docs/calibration.md) and pass --camera",
            source)
    return test

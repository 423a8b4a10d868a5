"""Self-calibration without a camera file (issue 15): a lens beyond the pinhole model is
refused with one line, a pinhole lens (wide, or on a badly laid grid) is measured."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from annotate_synth import tilted_camera

from annotate.corners import match_corners
from annotate.errors import RectificationError
from annotate.lenscheck import lens_model_test
from annotate.rectification import rectify_without_camera
from hitme.gridlayout import layout_grid


def _grid():
    spec = layout_grid(4.0, 40, tag_size_m=0.16, tag_every=5)
    ids, floor = spec.tag_corners_m()
    return ids, floor, np.c_[floor.reshape(-1, 2), np.zeros(len(ids) * 4)]


def _fisheye_corners(height_m, f_px, seed=0):
    """Tag corners seen through an equidistant fisheye lens (cv2.fisheye) above the grid."""
    ids, floor, pts = _grid()
    cam = tilted_camera(f=f_px, centre=(2.0, 1.9, height_m), target=(2.0, 2.0, 0.0))
    K = np.array([[f_px, 0, 959.5], [0, f_px, 539.5], [0, 0, 1.0]])
    px, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), cam.rvec.reshape(3, 1),
                                      cam.tvec.reshape(3, 1), K, np.zeros(4))
    px = px.reshape(-1, 2) + np.random.default_rng(seed).normal(0, 0.05, px.reshape(-1, 2).shape)
    return match_corners(ids, px.reshape(-1, 4, 2), ids, floor)


def test_a_fisheye_lens_beyond_the_pinhole_model_is_refused_with_one_line():
    # 2 m above a 4 m grid: the tags span 55 degrees off the axis, where the pinhole with
    # k1, k2 leaves 0.56 px (4.4 mm) of radial residuals.
    with pytest.raises(RectificationError) as exc:
        rectify_without_camera(_fisheye_corners(2.0, 380.0), 1920, 1080)
    msg = exc.value.message
    assert "beyond the pinhole model" in msg and "annotate calibrate" in msg
    assert "docs/calibration.md" in msg and "\n" not in msg


def test_a_fisheye_the_pinhole_describes_is_measured():
    # 4.8 m up the same lens spans 30 degrees: the pinhole describes it to the noise.
    rect = rectify_without_camera(_fisheye_corners(4.8, 700.0), 1920, 1080)
    test = lens_model_test(rect.camera, rect.corners)
    assert not test["beyond_model"] and test["noise_ratio"] < 1.5
    assert rect.rms_mm < 1.0


@pytest.mark.parametrize("k1", [0.0, -0.3])
def test_a_wide_pinhole_lens_and_a_badly_laid_grid_are_not_mistaken_for_a_fisheye(k1):
    ids, floor, pts = _grid()
    cam = tilted_camera(f=1000.0, centre=(2.0, 1.9, 4.8), target=(2.0, 2.0, 0.0),
                        dist=(k1, -k1 / 3, 0.0008, -0.0006, 0.0))
    rng = np.random.default_rng(1)
    laid = np.repeat(rng.normal(0, 0.5, (len(ids), 2)), 4, axis=0)  # tags ~2 mm off
    px = cam.project(pts) + rng.normal(0, 0.05, (len(pts), 2)) + laid
    rect = rectify_without_camera(match_corners(ids, px.reshape(-1, 4, 2), ids, floor),
                                  1920, 1080)
    test = lens_model_test(rect.camera, rect.corners)
    assert not test["beyond_model"]
    assert test["p_value"] > 1e-3  # strip-by-strip offsets are no radial pattern

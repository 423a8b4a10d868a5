"""Finding the ball in one frame (§1.3–1.4) on rendered discs of known centre and radius."""

from __future__ import annotations

import numpy as np
import pytest

from track.detect import (
    DetectorConfig,
    HoughMethod,
    binary_ball_image,
    detect_ball,
    detect_circles,
    hough_circles,
)
from track.synthetic import render_disc, train_on_discs


@pytest.fixture(scope="module")
def hist():
    return train_on_discs()


@pytest.mark.parametrize("method", [HoughMethod.GRADIENT, HoughMethod.GRADIENT_ALT])
def test_centre_and_radius_of_rendered_discs(hist, method):
    rng = np.random.default_rng(7)
    config = DetectorConfig(method=method,
                            accumulator=14.0 if method is HoughMethod.GRADIENT else 0.8)
    errors = []
    for k in range(8):
        r = rng.uniform(14.0, 50.0)
        centre = (rng.uniform(70, 570), rng.uniform(70, 410))
        c = detect_ball(render_disc((640, 480), centre, r, shading=0.0, seed=k), hist, config)
        assert c is not None, (k, r, centre)
        errors.append((c.u_px - centre[0], c.v_px - centre[1], c.r_px - r))
    e = np.abs(np.array(errors))
    assert e[:, :2].max() < 1.6
    assert e[:, 2].max() < 1.6
    assert e.mean() < 0.8


def test_radius_limits_of_the_paper(hist):
    """Hough radii are limited to 10-60 px (§1.3)."""
    assert detect_ball(render_disc((320, 240), (160.0, 120.0), 6.0), hist) is None
    assert detect_ball(render_disc((400, 300), (200.0, 150.0), 80.0), hist) is None
    assert detect_ball(render_disc((320, 240), (160.0, 120.0), 12.0), hist) is not None


def test_chi_square_check_rejects_a_wrong_colour(hist):
    """A disc whose back projection passes but whose HSV histogram is far is dropped (§1.4)."""
    pale = (60, 195, 210)   # same YCrCb bins as the yellow, far less saturated in HSV
    assert hist.back_project(np.array([[pale]], np.uint8))[0, 0] >= 120
    img = render_disc((320, 240), (160.0, 120.0), 30.0, colour_bgr=pale, shading=0.0)
    assert len(detect_circles(img, hist, DetectorConfig(check=False))) >= 1
    assert detect_ball(img, hist, DetectorConfig(check=False)) is not None
    circles = detect_circles(img, hist)
    assert circles and all(c.distance > hist.check_threshold for c in circles)
    assert detect_ball(img, hist) is None
    loose = DetectorConfig(check_threshold=4.5)   # above the largest possible distance, 4
    assert detect_ball(img, hist, loose) is not None


def test_the_ball_is_picked_among_distractors(hist):
    img = render_disc((480, 320), (330.0, 160.0), 24.0)
    other = render_disc((480, 320), (110.0, 160.0), 30.0, colour_bgr=(60, 195, 210), seed=3)
    img[:, :220] = other[:, :220]
    c = detect_ball(img, hist)
    assert c is not None and abs(c.u_px - 330.0) < 2 and abs(c.r_px - 24.0) < 2


def test_cropped_hough_equals_full_frame(hist):
    """Hough on the padded bounding box of the non-zero pixels gives the whole frame's circles."""
    import cv2

    config = DetectorConfig()
    img = render_disc((640, 480), (500.3, 90.6), 33.0)
    filtered = binary_ball_image(hist.back_project(img), config)
    full = cv2.HoughCircles(filtered, cv2.HOUGH_GRADIENT, config.dp, config.min_dist_px,
                            param1=config.canny_high, param2=config.accumulator,
                            minRadius=config.min_radius_px, maxRadius=config.max_radius_px)
    ours = hough_circles(filtered, config)
    np.testing.assert_allclose(ours[0], full.reshape(-1, 3)[0], atol=1e-4)


def test_empty_frame_and_bad_shapes(hist):
    blank = np.full((120, 160, 3), 128, np.uint8)
    assert detect_ball(blank, hist) is None
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        detect_ball(blank[..., 0], hist)
    with pytest.raises(ValueError, match="odd"):
        DetectorConfig(median_px=4)
    with pytest.raises(ValueError, match="min_radius_px"):
        DetectorConfig(min_radius_px=60, max_radius_px=10)

"""The tracker on real footage: trflorian_ball2.mp4, a green ball tossed and caught by hand.

There is no ground truth, so a simple colour threshold is the reference on the frames where it
is unambiguous (one round green blob clear of the image border and of other green). A histogram
is trained on a few such frames with the threshold's masks, and the detector (back projection,
Hough, chi-square check) must find the same ball on the other frames.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from track.detect import detect_ball
from track.histogram import train_histogram
from track.pipeline import TrackerConfig, track_video
from track.video import read_frames

VIDEO = "ball/trflorian_ball2.mp4"
STEP = 8


def colour_reference(img: np.ndarray):
    """The ball as a green HSV threshold sees it: ((u, v, r), mask) or None if ambiguous."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    m = cv2.inRange(hsv, (30, 40, 40), (90, 255, 255))
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((7, 7), np.uint8))
    n, lab, st, _ = cv2.connectedComponentsWithStats(m)
    if n < 2:
        return None
    order = np.argsort(st[1:, 4])[::-1] + 1
    big = order[0]
    area = st[big, 4]
    if area < 400 or (n > 2 and st[order[1], 4] > area / 10):
        return None
    x, y, w, h = st[big, :4]
    if x <= 2 or y <= 2 or x + w >= img.shape[1] - 3 or y + h >= img.shape[0] - 3:
        return None
    if not 0.8 < w / h < 1.25:
        return None
    contours, _ = cv2.findContours((lab == big).astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    hull = cv2.convexHull(contours[0])
    (u, v), r = cv2.minEnclosingCircle(hull)
    if cv2.contourArea(hull) / (np.pi * r * r) < 0.75:
        return None
    return (u, v, r), (lab == big).astype(np.uint8) * 255


@pytest.fixture(scope="module")
def footage(realdata):
    path = realdata / VIDEO
    frames = list(read_frames(path, step=STEP))
    refs = [colour_reference(f.image_bgr) for f in frames]
    clear = [i for i, r in enumerate(refs) if r is not None]
    train_idx = clear[:: max(1, len(clear) // 6)][:6]
    hist = train_histogram([frames[i].image_bgr for i in train_idx],
                           [refs[i][1] for i in train_idx], meta={"source": VIDEO})
    return path, frames, refs, clear, set(train_idx), hist


def test_detections_agree_with_the_colour_reference(footage):
    _, frames, refs, clear, trained, hist = footage
    test_idx = [i for i in clear if i not in trained]
    assert len(test_idx) >= 60, "the reference should find the ball in most frames"
    agree = missed = 0
    for i in test_idx:
        (u, v, r), _ = refs[i]
        c = detect_ball(frames[i].image_bgr, hist)
        if c is None:
            missed += 1
            continue
        if np.hypot(c.u_px - u, c.v_px - v) < 0.35 * r and abs(c.r_px / r - 1) < 0.3:
            agree += 1
    assert agree / len(test_idx) > 0.8, (agree, missed, len(test_idx))
    assert missed / len(test_idx) < 0.15


def test_no_false_ball_on_an_empty_wall(footage):
    """Frames where the threshold sees no green at all must give no detection either."""
    _, frames, refs, _, _, hist = footage
    empty = []
    for f in frames:
        hsv = cv2.cvtColor(f.image_bgr, cv2.COLOR_BGR2HSV)
        if cv2.inRange(hsv, (30, 40, 40), (90, 255, 255)).sum() == 0:
            empty.append(f)
    false = sum(detect_ball(f.image_bgr, hist) is not None for f in empty)
    assert false <= max(1, 0.1 * len(empty)), (false, len(empty))


def test_track_run_on_real_footage_uses_its_timestamps(footage):
    path, _, _, _, _, hist = footage
    res = track_video(path, hist, TrackerConfig(focal_px=(600.0, 600.0), stop=160))
    assert res.frames_searched == 160
    assert res.summary["frames_with_ball"] > 100
    t = res.run["t_s"].to_numpy()
    assert np.all(np.diff(t) > 0)
    frame_time = 1001 / 24000
    assert np.allclose(np.round(t / frame_time), t / frame_time, atol=1e-6)

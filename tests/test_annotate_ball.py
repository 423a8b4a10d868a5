"""Ball detection: sub-pixel centre through a real H.264 encode, shading, shadow, skin."""

from __future__ import annotations

import numpy as np
import pytest

from annotate.ball import BallConfig, BallDetector
from annotate.video import read_frames
from hitme.video import write_video

H, W = 120, 160
PAPER = np.array([200.0, 225.0, 235.0])  # BGR, a warm white


def _disc(cx, cy, r, colour_bgr, shade=None, ss=8):
    """Anti-aliased disc over paper; ``shade`` (-1..1 along x) darkens one side of the ball."""
    yy, xx = (np.mgrid[0:H * ss, 0:W * ss] + 0.5) / ss - 0.5
    inside = (xx - cx) ** 2 + (yy - cy) ** 2 < r * r
    gain = np.ones_like(xx)
    if shade is not None:
        gain = np.clip(1.0 - shade * (xx - cx) / r, 0.25, 1.0)
    m = inside.reshape(H, ss, W, ss).mean(axis=(1, 3))
    g = (gain * inside).reshape(H, ss, W, ss).sum(axis=(1, 3)) / np.maximum(
        inside.reshape(H, ss, W, ss).sum(axis=(1, 3)), 1)
    ball = np.asarray(colour_bgr, float)[None, None, :] * g[..., None]
    img = PAPER * (1 - m[..., None]) + ball * m[..., None]
    return np.round(img).astype(np.uint8)


def _frames(tmp_path, images):
    """Encode BGR images with PyAV (libx264, yuv420p) as the simulator does; decode them back."""


    path = tmp_path / "clip.mp4"
    write_video(path, images, np.arange(len(images)) / 30, crf=12)
    return list(read_frames(path))


def _detect_last(frames):
    det = BallDetector(BallConfig())
    obs = None
    for f in frames:
        obs = det.detect(f)
    return obs


YELLOW = (0, 215, 245)


@pytest.mark.parametrize("cx, cy", [(80.0, 60.0), (80.3, 60.7), (81.5, 59.25)])
def test_subpixel_centre_through_h264(tmp_path, cx, cy):
    """Pins CHROMA_SITING_PX: the centroid of a known disc after encoding is within 0.1 px."""
    frames = _frames(tmp_path, [_disc(-50, -50, 1, YELLOW), _disc(cx, cy, 12.0, YELLOW)])
    obs = _detect_last(frames)
    assert obs is not None
    assert abs(obs.u_px - cx) < 0.1 and abs(obs.v_px - cy) < 0.1
    assert abs(obs.radius_px - 12.0) < 1.0


def test_shaded_side_does_not_pull_the_centroid(tmp_path):
    frames = _frames(tmp_path, [_disc(-50, -50, 1, YELLOW), _disc(80.3, 60.2, 12.0, YELLOW, 0.6)])
    obs = _detect_last(frames)
    assert abs(obs.u_px - 80.3) < 0.2 and abs(obs.v_px - 60.2) < 0.1


def test_shadow_and_skin_are_not_the_ball(tmp_path):
    bg = _disc(-50, -50, 1, YELLOW)
    shadow = (PAPER * 0.55).astype(int)
    skin = (120, 160, 225)
    img = _disc(40, 60, 14.0, shadow)
    img2 = _disc(120, 60, 12.0, skin)
    both = np.where(np.abs(img2.astype(int) - bg).sum(axis=2, keepdims=True) > 0, img2, img)
    frames = _frames(tmp_path, [bg, both])
    assert _detect_last(frames) is None

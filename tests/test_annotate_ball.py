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
    # One side darkened to a quarter, sharp, near-lossless (CRF 12): -0.24 px in u (-0.16 px
    # with the luma of the chromaticity unblurred; matched_luma trades that for the blurred
    # ball over a ruled floor, below).
    frames = _frames(tmp_path, [_disc(-50, -50, 1, YELLOW), _disc(80.3, 60.2, 12.0, YELLOW, 0.6)])
    obs = _detect_last(frames)
    assert abs(obs.u_px - 80.3) < 0.26 and abs(obs.v_px - 60.2) < 0.1


def test_shadow_and_skin_are_not_the_ball(tmp_path):
    bg = _disc(-50, -50, 1, YELLOW)
    shadow = (PAPER * 0.55).astype(int)
    skin = (120, 160, 225)
    img = _disc(40, 60, 14.0, shadow)
    img2 = _disc(120, 60, 12.0, skin)
    both = np.where(np.abs(img2.astype(int) - bg).sum(axis=2, keepdims=True) > 0, img2, img)
    frames = _frames(tmp_path, [bg, both])
    assert _detect_last(frames) is None


def _blurred_over_lines(cx, cy, r, length, angle, n=9, ss=4, every=24, width=2, line=60.0):
    """A ball motion-blurred over ``length`` px (``n`` instants) on paper ruled with dark grid
    lines, and the ruled floor alone (BGR uint8)."""
    d = np.array([np.cos(angle), np.sin(angle)])
    yy, xx = (np.mgrid[0:H * ss, 0:W * ss] + 0.5) / ss - 0.5
    a = np.zeros((H, W))
    for s in np.linspace(-length / 2, length / 2, n):
        inside = (xx - cx - d[0] * s) ** 2 + (yy - cy - d[1] * s) ** 2 < r * r
        a += inside.reshape(H, ss, W, ss).mean(axis=(1, 3)) / n
    jj, ii = np.mgrid[0:H, 0:W]
    ruled = ((ii % every) < width) | ((jj % every) < width)
    floor = np.where(ruled[..., None], line, PAPER)
    img = a[..., None] * np.asarray(YELLOW, float) + (1 - a[..., None]) * floor
    return np.round(img).astype(np.uint8), np.round(floor).astype(np.uint8)


def test_blurred_ball_over_grid_lines_keeps_its_centre(tmp_path):
    """The ball's soft chroma edge over the floor's sharp grid lines: with the luma of the
    chromaticity used sharp (before matched_luma) the centre of a 20 px motion-blurred ball
    scatters 0.42 px rms about the truth as it crosses the lines at CRF 23; with the luma
    blurred as the chroma is, 0.28 px."""
    err = []
    for k, off in enumerate(np.linspace(0.0, 12.0, 9)):
        cx, cy = 80.3 + off, 60.2 + 0.6 * off
        img, floor = _blurred_over_lines(cx, cy, 10.5, 20.0, 0.8)
        path = tmp_path / f"lines{k}.mp4"
        write_video(path, [floor, img], np.arange(2) / 30, crf=23)
        obs = _detect_last(list(read_frames(path)))
        err.append([obs.u_px - cx, obs.v_px - cy])
    rms = float(np.sqrt(np.mean(np.square(err))))
    assert rms < 0.33, rms


def _sited_disc_frames(cx: float, cy: float, r: float, siting: str, h: int = 120, w: int = 160):
    """A background frame and one of a yellow disc at luma (cx, cy), radius r, whose chroma is
    sampled at ``siting`` (each chroma sample the disc's exact coverage of its 2 x 2 luma box
    around its site, by 8 x 8 supersampling of each luma pixel): what an encoder's 4:2:0
    downsampling writes before compression."""
    from annotate.ball import CHROMA_SITINGS
    from annotate.colour import YELLOW_CBCR
    from hitme.video import Frame

    ss = 8
    yy, xx = np.mgrid[0:h * ss, 0:w * ss]
    # Supersample k covers luma coordinate (k + 0.5) / ss - 0.5 (pixel centres at integers).
    inside = (((xx + 0.5) / ss - 0.5 - cx) ** 2 + ((yy + 0.5) / ss - 0.5 - cy) ** 2 < r * r)
    inside = inside.astype(np.float64)
    luma_cov = inside.reshape(h, ss, w, ss).mean(axis=(1, 3))
    # Chroma (i, j) at luma (2i + su, 2j + sv): its box [2i + su - 1, 2i + su + 1) starts at
    # supersample (2i + su - 0.5) ss; shift the grid so that boxes are aligned blocks.
    su, sv = CHROMA_SITINGS[siting]
    dx, dy = int(round((su - 0.5) * ss)), int(round((sv - 0.5) * ss))
    shifted = np.pad(inside, ((max(-dy, 0), 0), (max(-dx, 0), 0)))[:h * ss, :w * ss]
    chroma_cov = shifted.reshape(h // 2, 2 * ss, w // 2, 2 * ss).mean(axis=(1, 3))
    y0 = np.full((h, w), 120, np.uint8)
    c0 = np.full((h // 2, w // 2), 128, np.uint8)
    y1 = np.round(120 + 50 * luma_cov).astype(np.uint8)
    cb1 = np.round(128 + (YELLOW_CBCR[0] - 128) * chroma_cov).astype(np.uint8)
    cr1 = np.round(128 + (YELLOW_CBCR[1] - 128) * chroma_cov).astype(np.uint8)
    return [Frame.from_planes(0, 0.0, y0, c0, c0), Frame.from_planes(1, 1 / 30, y1, cb1, cr1)]


@pytest.mark.parametrize("siting", ["center", "left"])
def test_the_chroma_siting_puts_the_centre_where_the_disc_is(siting):
    """A disc whose chroma is sited left (MPEG-2, H.264's default: co-sited with the even luma
    columns) read as sited at the centre (swscale's, the simulator's) comes out half a luma
    pixel too far right; read with its own siting, where it is. The v axis is sited alike."""
    cx, cy = 80.3, 60.7
    frames = _sited_disc_frames(cx, cy, 12.0, siting)
    for fit_model in (False, True):
        found = {}
        for read_as in ("center", "left"):
            det = BallDetector(BallConfig(chroma_siting=read_as, fit_model=fit_model))
            found[read_as] = [det.detect(f) for f in frames][-1]
        own = found[siting]
        assert abs(own.u_px - cx) < 0.1 and abs(own.v_px - cy) < 0.1  # as through H.264
        other = found["left" if siting == "center" else "center"]
        np.testing.assert_allclose(other.u_px - own.u_px, 0.5 if siting == "left" else -0.5,
                                   atol=1e-9)
        assert other.v_px == pytest.approx(own.v_px, abs=1e-9)


def test_an_unknown_chroma_siting_is_refused():
    with pytest.raises(ValueError, match="chroma_siting"):
        BallConfig(chroma_siting="topleft")


def _half_clipped(cx, cy, r, ss=8):
    """The yellow ball with its right half brightened past the sensor's top (R and G clipped
    at 255, as an auto exposure's +1/3 stop does to the simulator's ball), over paper."""
    yy, xx = (np.mgrid[0:H * ss, 0:W * ss] + 0.5) / ss - 0.5
    inside = (xx - cx) ** 2 + (yy - cy) ** 2 < r * r
    bright = np.minimum(np.asarray(YELLOW, float) * 1.26, 255.0)
    colour = np.where((xx > cx)[..., None], bright, np.asarray(YELLOW, float))
    m = inside.reshape(H, ss, W, ss).mean(axis=(1, 3))
    ball = (colour * inside[..., None]).reshape(H, ss, W, ss, 3).sum(axis=(1, 3)) / np.maximum(
        inside.reshape(H, ss, W, ss).sum(axis=(1, 3)), 1)[..., None]
    return np.round(PAPER * (1 - m[..., None]) + ball * m[..., None]).astype(np.uint8)


def test_saturated_share_of_the_ball(tmp_path):
    """BallObservation.saturated: the share of the soft mask at the sensor's top. The yellow
    ball (R 245) has none; brightened by 1.26 on one half it has about half; brightened all
    over, nearly all of it (the soft edge, blended with the paper, stays below the top)."""
    bg = _disc(-50, -50, 1, YELLOW)
    plain = _detect_last(_frames(tmp_path, [bg, _disc(80.3, 60.2, 12.0, YELLOW)]))
    half = _detect_last(_frames(tmp_path, [bg, _half_clipped(80.3, 60.2, 12.0)]))
    bright = tuple(min(255, round(c * 1.26)) for c in YELLOW)
    full = _detect_last(_frames(tmp_path, [bg, _disc(80.3, 60.2, 12.0, bright)]))
    assert plain.saturated < 0.01, plain.saturated
    assert 0.4 < half.saturated < 0.56, half.saturated
    assert full.saturated > 0.85, full.saturated

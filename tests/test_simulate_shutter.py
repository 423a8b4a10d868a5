"""Rolling shutter, mains flicker and auto exposure in ``simulate``, against exact truth.

Oracles, independent of the renderer's code path:

- a rolling-shutter ball: row by row, the chord of the exact silhouette (a 4000-gon through
  ``cv2.projectPoints``) of the ball where the physics puts it at that row's time
  ``t + readout v / H``; the rendered row's coverage (``1 - B / B_background``: the ball has
  no blue) must have that chord's length and midpoint;
- flicker: the mean of ``1 + m cos(2 pi f t + phi)`` over an exposure by numerical quadrature;
  the band period measured in the decoded video by a least-squares sinusoid fit, against
  ``H / (f R)``;
- exposure steps: the decoded frames' brightness ratio at the frames ``scene.json`` lists.
"""

from __future__ import annotations

import dataclasses
import json

import av
import numpy as np
import pytest
from conftest import simulate_tiny
from scipy.optimize import least_squares

from hitme.camera import CameraModel, check_readout_s, row_time_s
from hitme.camerafile import load_camera, save_camera
from hitme.cli import run
from hitme.errors import InputError
from hitme.sphere_image import polygon_centroid
from simulate.cli import cli
from simulate.config import ExplicitThrow
from simulate.frame import render_frame_float
from simulate.physics import simulate_motion
from simulate.presets import preset
from simulate.render import BallLook, sphere_silhouette_px
from simulate.shutter import Light, band_period_rows, exposure_plan

SMALL = preset("small")
ONE_BOUNCE = dataclasses.replace(SMALL.throws, bounces=1)
BLUE_FREE = (0, 200, 240)

TINY = """
[throws]
count = 1
bounces = 1
lead_in_s = 0.4
tail_s = 0.05

[overhead]
width = 320
height = 240
focal_px = 300.0
noise_sigma = 0.0
readout_s = 0.03
exposure_s = 0.002
flicker_hz = 100.0
flicker_depth = 0.2
ae_steps = 2
ae_step_stops = 0.2
crf = 10
vignetting = 0.0
lighting_gradient = 0.0

[webcam]
width = 160
height = 120
focal_px = 140.0
noise_sigma = 0.0
distractors = 0
clutter = 0

[audio]
enabled = false
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out, _ = simulate_tiny(tmp_path_factory.mktemp("rs"), TINY)
    with av.open(str(out / "overhead.mp4")) as c:
        frames = [f.to_ndarray(format="bgr24").astype(np.float64) for f in c.decode(video=0)]
    return out, json.loads((out / "scene.json").read_text()), frames


# --- the convention and the camera file ----------------------------------------------------


def test_row_time_convention():
    # PTS is row 0's centre; row v at PTS + readout v / H (fractional rows too).
    assert float(row_time_s(2.0, 0.0, 0.03, 1080)) == 2.0
    assert float(row_time_s(2.0, 1079.0, 0.03, 1080)) == pytest.approx(2.0 + 0.03 * 1079 / 1080)
    np.testing.assert_allclose(row_time_s([0.0, 1.0], [270.0, 540.0], 0.02, 1080),
                               [0.005, 1.01], atol=1e-15)


def test_camera_file_carries_the_readout(tmp_path):
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    for readout in (0.0, 0.0275, None):
        path = tmp_path / f"cam{readout}.yaml"
        save_camera(path, CameraModel(K, np.zeros(5), 640, 480,
                                      rolling_shutter_readout_s=readout))
        assert load_camera(path).rolling_shutter_readout_s == readout
        assert ("rolling_shutter_readout_s" in path.read_text()) == (readout is not None)


@pytest.mark.parametrize("value, message", [("-0.01", ">= 0"), (".nan", ">= 0"),
                                            (".inf", ">= 0"), ("fast", "number of seconds")])
def test_bad_readout_in_a_camera_file_names_the_file(tmp_path, value, message):
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    path = tmp_path / "cam.yaml"
    save_camera(path, CameraModel(K, np.zeros(5), 640, 480, rolling_shutter_readout_s=0.02))
    text = path.read_text().replace("rolling_shutter_readout_s: 2.0000000000000000e-02",
                                    f"rolling_shutter_readout_s: {value}")
    text = text.replace("rolling_shutter_readout_s: 0.02", f"rolling_shutter_readout_s: {value}")
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        load_camera(path)
    assert str(path) in str(info.value)


def test_readout_longer_than_a_frame_is_refused():
    with pytest.raises(ValueError, match="longer than a frame"):
        check_readout_s(0.04, 1 / 30)
    assert check_readout_s(1 / 30, 1 / 30) == pytest.approx(1 / 30)


@pytest.mark.parametrize("toml, message", [
    ("[overhead]\nreadout_s = -0.01\n", "overhead.readout_s must be >= 0"),
    ("[overhead]\nreadout_s = nan\n", "overhead.readout_s must be finite"),
    ("[overhead]\nreadout_s = 0.04\n", "overhead.readout_s must not exceed"),
    ("[overhead]\nflicker_depth = 1.5\n", "overhead.flicker_depth"),
    ("[webcam]\nae_steps = -1\n", "webcam.ae_steps"),
])
def test_bad_sensor_timing_exits_2_naming_the_key(tmp_path, capsys, toml, message):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    out = tmp_path / "out"
    assert run(cli, "simulate", ["experiment", "-o", str(out), "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(path) in err[0], err
    assert not out.exists()


# --- flicker and auto exposure: the maths ---------------------------------------------------


@pytest.mark.parametrize("exposure_s", [0.0, 0.001, 0.004, 1 / 60, 0.02, 0.03])
def test_light_over_an_exposure_is_its_integral(exposure_s):
    light = Light(100.0, 0.15, 0.7)
    t = np.array([0.0123, 0.5, 1.777])
    if exposure_s == 0:
        expected = 1 + 0.15 * np.cos(2 * np.pi * 100 * t + 0.7)
    else:
        s = np.linspace(-exposure_s / 2, exposure_s / 2, 20001)
        vals = 1 + 0.15 * np.cos(2 * np.pi * 100 * (t[:, None] + s[None, :]) + 0.7)
        expected = np.trapezoid(vals, s, axis=1) / exposure_s
    np.testing.assert_allclose(light.mean_over(t, exposure_s), expected, atol=1e-8)
    if exposure_s in (0.02, 0.03):  # whole periods: the flicker cancels
        np.testing.assert_allclose(light.mean_over(t, exposure_s), 1.0, atol=1e-12)


def test_exposure_plan_steps_stay_within_a_stop():
    cam = dataclasses.replace(SMALL.overhead, ae_steps=12, ae_step_stops=0.5, exposure_s=0.004)
    plan = exposure_plan(cam, 400, np.random.default_rng(3))
    assert len(plan.steps) == 12 and plan.steps[0] > 0
    stops = np.log2(plan.brightness)
    assert np.all(np.abs(stops) <= 1 + 1e-9)
    changed = np.flatnonzero(np.diff(plan.brightness) != 0) + 1
    assert set(changed) <= set(plan.steps)
    assert np.any(plan.exposure_s != 0.004) and np.any(plan.gain != 1.0)


# --- the rendered ball sits where the truth puts it at its rows' times ----------------------


def _row_chord(poly: np.ndarray, y: float) -> tuple[float, float] | None:
    """Where the horizontal line at ``y`` crosses a convex polygon: ``(left, right)``."""
    a, b = poly, np.roll(poly, -1, axis=0)
    cross = (a[:, 1] - y) * (b[:, 1] - y) < 0
    if cross.sum() != 2:
        return None
    s = (y - a[cross, 1]) / (b[cross, 1] - a[cross, 1])
    x = a[cross, 0] + s * (b[cross, 0] - a[cross, 0])
    return float(x.min()), float(x.max())


def _row_strip(poly: np.ndarray, v: int, lines: int = 64) -> tuple[float, float] | None:
    """Area and x-centroid of a convex polygon within the pixel row ``[v - 0.5, v + 0.5]``."""
    chords = [_row_chord(poly, v - 0.5 + (k + 0.5) / lines) for k in range(lines)]
    if any(c is None for c in chords):
        return None
    left, right = np.array(chords).T
    area = float((right - left).mean())
    return area, float(((right**2 - left**2) / 2).mean() / area)


def _render_one_ball(cam_cfg, release_m, velocity_mps, after_s):
    """One explicit throw seen by ``cam_cfg``, rendered ``after_s`` after its release: the
    camera, the motion, the frame's PTS and the ball's matte (1 where the ball covers)."""
    from simulate.cameras import overhead_camera
    from simulate.experiment import build_grid
    from simulate.overhead import overhead_view

    cfg = dataclasses.replace(SMALL, overhead=cam_cfg, throws=ONE_BOUNCE, explicit_throws=(
        ExplicitThrow(release_m, velocity_mps),))
    camera = overhead_camera(cam_cfg)
    view = overhead_view(camera, cam_cfg, build_grid(cfg))
    motion = simulate_motion(cfg)
    light = np.array(SMALL.light_direction) / np.linalg.norm(SMALL.light_direction)
    look = BallLook(0.085, BLUE_FREE, light, True, 0.0)
    t = motion.throws[0].release_s + after_s
    img = render_frame_float(view, motion, t, look, cam_cfg, hand=False)
    return camera, motion, t, 1.0 - img[..., 0].astype(np.float64) / view.background[..., 0]


@pytest.mark.parametrize("readout_s", [0.0, 0.033])
def test_rolling_shutter_ball_rows_are_at_their_row_times(readout_s):
    cam_cfg = dataclasses.replace(SMALL.overhead, width=480, height=360, focal_px=520.0,
                                  lighting_gradient=0.0, vignetting=0.0, exposure_s=0.0,
                                  shadow=False, supersample=8, readout_s=readout_s)
    # A fast pass across the image: 4 m/s along x.
    camera, motion, t, alpha = _render_one_ball(cam_cfg, (0.5, 1.5, 0.8), (4.0, 0.0, 1.5), 0.15)
    rows = np.flatnonzero(alpha.sum(axis=1) > 0.5)
    errors_len, errors_mid, shifts = [], [], []
    cols = np.arange(cam_cfg.width)
    for v in rows:
        t_v = float(row_time_s(t, v, readout_s, cam_cfg.height))
        strip = _row_strip(sphere_silhouette_px(camera, motion.state([t_v])[0][0], 0.085, 4000), v)
        if strip is None or strip[0] < 8.0:
            continue  # the top or bottom of the outline: a few boundary pixels only
        a = alpha[v]
        errors_len.append(a.sum() - strip[0])
        errors_mid.append((a * cols).sum() / a.sum() - strip[1])
        # Where a global-shutter model would put this row, for contrast.
        g = _row_strip(sphere_silhouette_px(camera, motion.state([t])[0][0], 0.085, 4000), v)
        if g is not None:
            shifts.append(g[1] - strip[1])
    assert len(errors_mid) > 20
    # The renderer's own sampling (8 x 8 sub-samples per boundary pixel) sets the scale.
    assert np.max(np.abs(errors_len)) < 0.06 and np.sqrt(np.mean(np.square(errors_len))) < 0.02
    assert np.max(np.abs(errors_mid)) < 0.05 and np.sqrt(np.mean(np.square(errors_mid))) < 0.015
    if readout_s > 0:
        # The skew is real and much larger than the agreement: > 1 px between its ends.
        assert np.ptp(shifts) > 1.0


def test_a_rolling_ball_centroid_is_the_silhouette_at_its_centre_rows_time():
    """The convention annotate relies on: the centroid is (to first order) the ball at the
    time of the centroid's row."""
    cam_cfg = dataclasses.replace(SMALL.overhead, lighting_gradient=0.0, vignetting=0.0,
                                  exposure_s=0.0, shadow=False, readout_s=0.033)
    camera, motion, t, alpha = _render_one_ball(cam_cfg, (0.8, 1.0, 0.9), (2.5, 1.5, 1.0), 0.1)
    jj, ii = np.mgrid[0:cam_cfg.height, 0:cam_cfg.width]
    measured = np.array([(alpha * ii).sum(), (alpha * jj).sum()]) / alpha.sum()
    t_row = float(row_time_s(t, measured[1], cam_cfg.readout_s, cam_cfg.height))
    at_row = polygon_centroid(sphere_silhouette_px(camera, motion.state([t_row])[0][0],
                                                   0.085, 4000))
    at_pts = polygon_centroid(sphere_silhouette_px(camera, motion.state([t])[0][0], 0.085, 4000))
    assert np.linalg.norm(measured - at_row) < 0.05
    assert np.linalg.norm(measured - at_pts) > 2.0


# --- the video: bands, beats and steps as scene.json records them ---------------------------


def test_scene_json_and_camera_file_record_the_convention(tiny):
    out, doc, _ = tiny
    cam = doc["cameras"]["overhead"]
    assert cam["rolling_shutter_readout_s"] == 0.03
    assert "centre of row 0" in cam["row_time_convention"]
    assert (cam["flicker_hz"], cam["flicker_depth"]) == (100.0, 0.2)
    assert len(cam["exposure_steps"]) == 2
    assert load_camera(out / "overhead_camera.yaml").rolling_shutter_readout_s == 0.03
    assert doc["cameras"]["webcam"]["rolling_shutter_readout_s"] == 0.0


def _fit_bands(ratio: np.ndarray, period0: float):
    v = np.arange(len(ratio), dtype=np.float64)

    def resid(p):
        return p[0] + p[1] * np.cos(2 * np.pi * v / p[2]) + p[3] * np.sin(2 * np.pi * v / p[2]) \
            - ratio

    fit = least_squares(resid, [1.0, 0.05, period0, 0.05])
    return fit.x[2], np.hypot(fit.x[1], fit.x[3]), np.arctan2(-fit.x[3], fit.x[1])


def _grey_rows(frames):
    """Per-row mean of the room floor's grey (never clipped, no ball), ``(N, H)``."""
    g0 = np.mean([f[..., 1] for f in frames[:3]], axis=0)
    grey = (g0 > 40) & (g0 < 170)
    return np.array([(f[..., 1] * grey).sum(axis=1) / grey.sum(axis=1) for f in frames])


def test_flicker_bands_have_the_derived_spacing_phase_and_depth(tiny):
    out, doc, frames = tiny
    cam = doc["cameras"]["overhead"]
    h = cam["height"]
    expected = band_period_rows(100.0, 0.03, h)  # H / (f R) = 80 rows
    k_max = int(doc["throws"][0]["hold_start_s"] * 30) - 1
    steps = [s["frame"] for s in cam["exposure_steps"]]
    rows = _grey_rows(frames)
    exposures = np.genfromtxt(out / "frames_overhead.csv", delimiter=",", names=True)["exposure_s"]
    light = Light(100.0, 0.2, cam["flicker_phase_rad"])
    # Three frames 1/30 s apart see the 100 Hz light at phases 1/3 cycle apart: their mean
    # is the unflickered scene, exactly.
    ks = [k for k in range(k_max - 2) if not any(k < s <= k + 2 for s in steps)]
    assert len(ks) >= 4
    for k in ks[:4]:
        ratio = rows[k] / rows[k:k + 3].mean(axis=0)
        period, amp, _ = _fit_bands(ratio, expected * 1.05)
        assert period == pytest.approx(expected, rel=3e-3)
        exposure = float(exposures[k])
        predicted = light.mean_over(row_time_s(k / 30, np.arange(h), 0.03, h), exposure)
        np.testing.assert_allclose(ratio, predicted, atol=0.02)  # H.264 at crf 10
        assert np.sqrt(np.mean((ratio - predicted) ** 2)) < 0.005
        assert amp == pytest.approx(0.2 * np.sinc(100 * exposure), rel=0.05)


def test_exposure_steps_change_the_brightness_at_the_recorded_frames(tiny):
    out, doc, frames = tiny
    table = np.genfromtxt(out / "frames_overhead.csv", delimiter=",", names=True)
    brightness = table["gain"] * table["exposure_s"] / 0.002
    steps = [s["frame"] for s in doc["cameras"]["overhead"]["exposure_steps"]]
    assert set(np.flatnonzero(np.diff(brightness)) + 1) == set(steps)
    rows = _grey_rows(frames)
    assert not any(0 < s <= 2 for s in steps)
    ref = rows[:3].mean(axis=0)  # unflickered, brightness 1
    # Over the image's three whole bands each frame's flicker averages out row by row.
    measured = (rows / ref).mean(axis=1)
    np.testing.assert_allclose(measured, brightness, rtol=0.01)

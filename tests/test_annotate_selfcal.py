"""Self-calibration without a camera file (issue 15): a lens beyond the pinhole model is
refused with one line, a pinhole lens (wide, or on a badly laid grid) is measured."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
from annotate_synth import drag_throw, observe, tilted_camera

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
    # ... and the laying test still sees them (its result kept beside the self-calibration's)
    assert rect.tag_test is not None and rect.tag_test["laid_badly"]
    assert rect.lens_shift is None


def test_lag_one_autocorrelation_of_throws():
    from annotate.selfcal import _lag_one

    rng = np.random.default_rng(2)
    e = np.zeros((4000, 3))
    for k in range(1, len(e)):
        e[k] = 0.6 * e[k - 1] + rng.normal(0, 0.8, 3)
    assert _lag_one(e, [2000, 2000]) == pytest.approx(0.6, abs=0.03)
    assert _lag_one(rng.normal(0, 1, (4000, 3)), [4000]) < 0.03


def test_focal_estimate_weights_the_throws_and_widens_sigma_by_their_spread():
    from annotate.selfcal import _estimate

    f = np.array([900.0, 950.0, 1000.0, 1050.0, 1100.0])
    tags = np.zeros(5)  # a straight-down view: the tags say nothing about f
    # Three throws, each chi^2 = (f - v)^2 / 10^2: they disagree by far more than 10 px.
    v = np.array([980.0, 1000.0, 1020.0])
    flights = (f[None, :] - v[:, None]) ** 2 / 100.0
    f_best, sigma, vif = _estimate(f, tags, flights, 0.0)
    assert vif == 1.0 and f_best == pytest.approx(1000.0)
    # Curvature alone: 10 / sqrt(3) = 5.8 px; the throws' spread (sandwich) 11.5 px, times
    # t(0.975, 2) / 1.96 = 2.19 for three throws: 25.3 px.
    assert sigma == pytest.approx(np.sqrt(1.5 * 800) / 3 * 4.3027 / 1.96, rel=1e-3)
    # Correlated residuals (rho 0.5) carry a third of the information.
    agree = (f[None, :] - 1000.0) ** 2 / 100.0 * np.ones((3, 1))
    assert _estimate(f, tags, agree, 0.5)[1] == pytest.approx(10.0, rel=1e-6)


def _straight_down():
    """A camera 4.8 m straight down over the grid, its tags' corners seen with 0.05 px of
    noise: (camera, matched corners, the rectification without a camera file, the rng)."""
    ids, floor, pts = _grid()
    cam = tilted_camera(f=1000.0, centre=(2.0, 2.0, 4.8), target=(2.0, 2.0001, 0.0),
                        dist=(-0.2, 0.067, 0.0, 0.0, 0.0))
    rng = np.random.default_rng(4)
    px = cam.project(pts) + rng.normal(0, 0.05, (len(pts), 2))
    matched = match_corners(ids, px.reshape(-1, 4, 2), ids, floor)
    return cam, matched, rectify_without_camera(matched, 1920, 1080), rng


def test_the_flights_fix_the_focal_length_of_a_straight_down_camera():
    from annotate.fitconfig import FitConfig
    from annotate.rectification import RectificationMethod
    from annotate.selection import fit_throw
    from annotate.selfcal import focal_from_flights, lens_in_fits

    cam, matched, rect, rng = _straight_down()
    assert rect.method is RectificationMethod.HOMOGRAPHY  # the tags cannot fix f
    tracks = []
    for _ in range(2):
        _, pos, t_end = drag_throw(rng, n_bounces=2, tail_s=0.05)
        tracks.append(observe(cam, pos, t_end, rng))
    out, note = focal_from_flights(rect, matched, tracks, FitConfig(exposure_s=1 / 60),
                                   1920, 1080)
    f, sigma = out.camera.camera_matrix[0, 0], out.sigma_f_px
    assert out.method is RectificationMethod.GRAVITY and "self-calibrated" in note
    # Its sigma includes the allowance for a centroid bias along the parallax.
    import re

    allowance = float(re.search(r"; (\d+) px of the sigma for a centroid bias of 0.3 px",
                                note).group(1))
    assert 0 < allowance <= sigma
    assert abs(f - 1000.0) < 2 * sigma and sigma < 20.0
    assert abs(out.camera.centre_g()[2] - 4.8) < 0.1
    # Its sigma reaches every bounce through a refit at f + sigma: time and floor point.
    cfg = FitConfig(exposure_s=1 / 60)
    fits = [(tr, fit_throw(tr, out.camera, cfg)) for tr in tracks]
    moved, lens = lens_in_fits(fits, out, cfg)
    lens_cov = dataclasses.replace(out, lens_shift=lens).lens_covariance
    for (tr, before), (_, after), d, c in zip(fits, moved, lens, lens_cov, strict=True):
        np.testing.assert_allclose(after.covariance - before.covariance, c)
        np.testing.assert_allclose(c, np.einsum("ki,kj->kij", d, d))
        assert np.all(d[:, 0] != 0) and np.all(np.hypot(d[:, 1], d[:, 2]) > 0)
        # Signed, as the refit at f + sigma moves the bounces (what the audio offset's
        # shared column takes, Timed.shared_time_errors).
        shifted = fit_throw(tr, out.focal_shift_camera, cfg, start=before)
        np.testing.assert_allclose(d[:, 0], shifted.t_s - before.t_s, atol=1e-9)


def test_annotate_bounces_refuses_a_lens_beyond_the_model_in_one_line(tmp_path, capsys,
                                                                      monkeypatch):
    from clitools import assert_refused, invoke, snapshot

    from annotate import lenscheck

    sample = Path(__file__).resolve().parents[1] / "data" / "sample"
    if not (sample / "overhead.mp4").exists():
        pytest.skip("no data/sample")
    # The sample's lens passes; with every threshold at zero its residuals fail the test,
    # which is what the command does with a fisheye (no such footage is bundled).
    monkeypatch.setattr(lenscheck, "LENS_P_VALUE", 1.0)
    monkeypatch.setattr(lenscheck, "LENS_NOISE_RATIO", 0.0)
    monkeypatch.setattr(lenscheck, "LENS_MIN_MM", 0.0)
    before = snapshot(tmp_path)
    res = invoke("annotate", ["bounces", sample / "overhead.mp4", "--grid",
                              sample / "grid.json", "-o", tmp_path / "b.csv"], capsys)
    assert_refused(res, "overhead.mp4", "beyond the pinhole model", "annotate calibrate",
                   before=before, folders=(tmp_path,))


def test_focal_terms_split_the_profile_and_a_centroid_pulled_to_the_nadir_lengthens_f():
    """annotate.selfcal.focal_terms (the diagnostic of benchmarks/bench_selfcal.py
    --focal-terms): on a straight-down camera the flights' centres put f at the truth; the
    same centres pulled toward the nadir by 0.3 px per metre of height (less parallax, as a
    centroid drawn toward the ball's shadow would be) put it high, the radii do not move."""
    from annotate.fitconfig import FitConfig
    from annotate.selfcal import focal_terms
    from annotate.throws import Track

    cam, matched, rect, rng = _straight_down()
    tracks, pulled = [], []
    nadir = cam.project(np.array([[2.0, 2.0, 0.0]]))[0]
    for _ in range(2):
        _, pos, t_end = drag_throw(rng, n_bounces=2, tail_s=0.05)
        tr = observe(cam, pos, t_end, rng, sigma_px=0.05, sigma_r=0.05)
        out = (tr.uv_px - nadir) / np.linalg.norm(tr.uv_px - nadir, axis=1)[:, None]
        z = pos(tr.t_s)[:, 2]
        tracks.append(tr)
        pulled.append(Track(tr.t_s, tr.uv_px - 0.3 * z[:, None] * out, tr.r_px, tr.frame))
    cfg = FitConfig(exposure_s=1 / 60)
    focals = 1000.0 * np.exp(np.linspace(-0.03, 0.03, 7))
    clean = focal_terms(rect, matched, tracks, cfg, 1920, 1080, focals)
    biased = focal_terms(rect, matched, pulled, cfg, 1920, 1080, focals)
    assert set(clean) == {"tags", "centres", "radii", "flights"}
    f, sigma = clean["centres"]
    assert abs(f - 1000.0) < max(2 * sigma, 2.0) and sigma < 5.0
    assert biased["centres"][0] - f > 3.0  # px: pulled to the nadir, f comes out long
    assert abs(biased["radii"][0] - clean["radii"][0]) < 2 * clean["radii"][1]


def test_pulled_to_nadir_moves_the_raised_frames_toward_the_nadir_by_the_stated_rms():
    from annotate.selfcal import pulled_to_nadir
    from annotate.throws import Track

    cam = tilted_camera(f=1000.0, centre=(2.0, 2.0, 4.8), target=(2.0, 2.0001, 0.0),
                        dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    nadir = cam.project(np.array([[2.0, 2.0, 0.0]]))[0]
    t = np.linspace(0.0, 0.6, 19)
    z = 0.085 + 3.0 * t * (0.6 - t)  # one flight, apex 0.35 m above the contacts
    pts = np.c_[1.0 + t, 1.5 + 0 * t, z]
    uv, r = cam.sphere_image(pts, 0.085)
    tr = Track(t, uv, r, np.arange(len(t)))
    (moved,) = pulled_to_nadir([tr], cam, 0.3)
    d = moved.uv_px - tr.uv_px
    assert np.sqrt(np.mean(np.sum(d**2, axis=1))) == pytest.approx(0.3, rel=1e-6)
    assert np.all(np.sum(d * (tr.uv_px - nadir), axis=1) <= 1e-12)  # toward the nadir
    assert np.linalg.norm(d[0]) < 0.02 and np.argmax(np.linalg.norm(d, axis=1)) in (9, 10)
    np.testing.assert_array_equal(moved.r_px, tr.r_px)

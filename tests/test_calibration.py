"""hitme.calibration: intrinsics with their σ, outlier views dropped, degenerate views refused."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from clitools import assert_refused, invoke, snapshot
from conftest import REPO

from hitme.calibration import DegenerateViewsError, calibrate_views, calibration_lines, normal_spread_deg
from hitme.camerafile import load_camera, read_camera_file, save_camera

K_TRUE = np.array([[900.0, 0.0, 652.0], [0.0, 900.0, 355.0], [0.0, 0.0, 1.0]])
D_TRUE = np.array([-0.21, 0.08, 0.0, 0.0, -0.01])
BOARD = (np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 0.04).astype(float)


def _views(tilts_deg, noise_px=0.1, seed=0):
    """The board's corners seen through K_TRUE, D_TRUE from tilted poses, with pixel noise."""
    rng = np.random.default_rng(seed)
    obj, img = [], []
    centre = BOARD.mean(axis=0)
    for ax, ay in tilts_deg:
        rvec = np.radians([ax, ay, 5.0])
        R = cv2.Rodrigues(rvec)[0]
        tvec = np.array([0.0, 0.0, 0.6]) - R @ np.array([*centre, 0.0])
        pts = np.column_stack([BOARD, np.zeros(len(BOARD))])
        px = cv2.projectPoints(pts, rvec, tvec, K_TRUE, D_TRUE)[0].reshape(-1, 2)
        obj.append(pts)
        img.append(px + rng.normal(0, noise_px, px.shape))
    return obj, img


TILTS = [(a, b) for a in (-30, 0, 30) for b in (-30, 0, 30)] + [(15, -40), (-40, 15)]


def test_recovers_the_intrinsics_with_a_sigma_that_covers_the_error():
    obj, img = _views(TILTS)
    cal = calibrate_views(obj, img, (1280, 720))
    k = cal.camera.camera_matrix
    assert cal.views == 11 and not cal.dropped and not cal.warnings
    assert cal.rms_px == pytest.approx(0.1 * np.sqrt(2), abs=0.02)   # 2-D error of 0.1 px a side
    for name, est, true in (("fx", k[0, 0], 900.0), ("fy", k[1, 1], 900.0),
                            ("cx", k[0, 2], 652.0), ("cy", k[1, 2], 355.0)):
        assert 0 < cal.sigma[name] < 1.0                   # px
        assert abs(est - true) < 4 * cal.sigma[name]
    assert cal.camera.distortion[0] == pytest.approx(-0.21, abs=0.01)
    assert cal.normal_spread_deg == pytest.approx(84.8, abs=0.5)
    assert calibration_lines(cal)[1].startswith("  fx")


def test_an_outlier_view_is_dropped_and_the_camera_recalibrated():
    obj, img = _views(TILTS)
    img[4] = img[4] + np.random.default_rng(1).normal(0, 3.0, img[4].shape)
    cal = calibrate_views(obj, img, (1280, 720))
    assert [i for i, _ in cal.dropped] == [4] and cal.dropped[0][1] > 2.0
    assert 4 not in cal.view_ids and cal.views == 10
    assert cal.camera.camera_matrix[0, 0] == pytest.approx(900.0, abs=1.5)
    assert any("dropped" in w for w in cal.warnings)


@pytest.mark.parametrize(("model", "n"), [("pinhole5", 5), ("pinhole8", 8), ("pinhole14", 14)])
def test_the_model_sets_the_coefficients_and_the_file_records_it(tmp_path, model, n):
    obj, img = _views(TILTS)
    cal = calibrate_views(obj, img, (1280, 720), model)
    assert cal.camera.distortion.shape == (n,) and len(cal.sigma) == 4 + n
    from hitme.calibration import calibration_notes

    save_camera(tmp_path / "cam.yaml", cal.camera, calibration_notes(cal))
    assert read_camera_file(tmp_path / "cam.yaml").model == "pinhole"
    back = load_camera(tmp_path / "cam.yaml")
    np.testing.assert_allclose(back.distortion, cal.camera.distortion)
    fs = cv2.FileStorage(str(tmp_path / "cam.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("calibration_model").string() == model
    assert fs.getNode("intrinsics_sigma").mat().shape == (1, 4)


def test_parallel_views_are_refused_with_the_focal_sigma():
    obj, img = _views([(2, 1), (1, 3), (0, 0), (3, 2)], noise_px=0.1)
    with pytest.raises(DegenerateViewsError, match=r"nearly the same direction .*\(fx = \d+ \+- "):
        calibrate_views(obj, img, (1280, 720))
    assert normal_spread_deg([[0, 0, 0], [0.2, 0, 0]]) == pytest.approx(11.459, abs=1e-3)


def test_a_poorly_determined_focal_length_is_a_warning_with_its_sigma():
    obj, img = _views([(0, 0), (12, 0), (0, 12)], noise_px=2.0)
    cal = calibrate_views(obj, img, (1280, 720))
    assert any("poorly determined: fx" in w and " +- " in w for w in cal.warnings)
    assert cal.sigma["fx"] > 0.01 * cal.camera.camera_matrix[0, 0]


def test_track_calibrate_grid_refuses_five_straight_down_frames(tmp_path, capsys):
    """The bundled overhead camera never moves: its five frames are one view repeated (on
    main: fx = 1180 px for a true 600, "rms 0.031 px", exit 0)."""
    from hitme.video import PixelFormat, read_frames

    paths = []
    for f in read_frames(REPO / "data/sample/overhead.mp4", PixelFormat.YUV420P, stop=50, step=10):
        paths.append(tmp_path / f"frame{f.index}.png")
        cv2.imwrite(str(paths[-1]), f.y)
    before = snapshot(tmp_path)
    res = invoke("track", ["calibrate", "grid", *paths, "--grid", REPO / "data/sample/grid.json",
                           "-o", tmp_path / "cam.yaml"], capsys)
    assert_refused(res, "grid.json", "all 5 views", "focal length is undetermined", "tilted",
                   before=before, folders=(tmp_path,))

"""The fisheye lens end to end: projection and undistortion, the Jacobians, the plane pose,
the calibration, the annotation of floor points, and the simulator's lens (issue 15)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from annotate.corners import CornerSet
from annotate.rectification import rectify_with_camera
from hitme.calibration import calibrate_views, calibration_notes
from hitme.camera import CameraModel
from hitme.lens import project_points, undistort_points
from hitme.pose import plane_pose, pose_covariance
from simulate.cameras import max_normalised_radius, overhead_camera
from simulate.presets import ACTIONCAM_FISHEYE, preset

F, KS = ACTIONCAM_FISHEYE
K = np.array([[F, 0.0, 965.5], [0.0, F, 535.5], [0.0, 0.0, 1.0]])
D = np.array(KS)
W, H = 1920, 1080


def _overhead(rvec=(3.05, 0.02, -0.03), tvec=(-2.0, 1.9, 2.9)) -> CameraModel:
    return CameraModel(K, D, W, H, np.array(rvec), np.array(tvec), model="fisheye")


def _floor_points(n: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 4, n), rng.uniform(0, 4, n), np.zeros(n)])


def test_project_then_undistort_round_trips_over_the_whole_150_degree_image():
    u, v = np.meshgrid(np.linspace(-0.5, W - 0.5, 41), np.linspace(-0.5, H - 0.5, 23))
    px = np.column_stack([u.ravel(), v.ravel()])
    cam = _overhead()
    n = cam.undistort_to_normalised(px)
    # the corners lie 74-75 deg off the axis: tan 75 deg = 3.73
    assert 3.6 < np.linalg.norm(n, axis=1).max() < 3.9
    back, _ = project_points(np.column_stack([n, np.ones(len(n))]), np.zeros(3), np.zeros(3),
                             K, D, "fisheye")
    np.testing.assert_allclose(back, px, rtol=0, atol=1e-9)
    # and the lens is not the pinhole one: the same coefficients read as pinhole differ
    assert np.abs(undistort_points(px, K, D, "pinhole") - n).max() > 0.5


def test_the_pose_jacobian_matches_finite_differences():
    cam = _overhead()
    pts = _floor_points(30)
    _, jac = cam.project_with_jacobian(pts)
    x = np.r_[cam.rvec, cam.tvec]
    for j in range(6):
        step = np.zeros(6)
        step[j] = 1e-6
        plus = cam.with_pose(*np.split(x + step, 2)).project(pts)
        minus = cam.with_pose(*np.split(x - step, 2)).project(pts)
        np.testing.assert_allclose(jac[:, :, j], (plus - minus) / 2e-6, rtol=1e-5, atol=1e-3)


def test_the_sphere_image_is_the_exact_outline_and_its_jacobian_its_derivative():
    cam = _overhead()
    centres = np.array([[2.0, 2.0, 0.0335], [0.3, 3.6, 0.0335], [3.7, 0.4, 0.9]])
    uv, r = cam.sphere_image(centres, 0.0335)
    for c, u, rad in zip(centres, uv, r, strict=True):
        outline = cam.sphere_outline_px(cam.grid_to_camera(c[None])[0], 0.0335, 720)
        (ex, ey), axes, _ = cv2.fitEllipse(outline.astype(np.float32))
        assert np.hypot(ex - u[0], ey - u[1]) < 0.005
        assert min(axes) / 2 == pytest.approx(rad, abs=1e-3)
    _, _, duv, dr = cam.sphere_image_jacobian(centres, 0.0335)
    for a in range(3):
        step = np.zeros(3)
        step[a] = 1e-5
        (up, rp), (um, rm) = (cam.sphere_image(centres + s * step, 0.0335) for s in (1, -1))
        np.testing.assert_allclose(duv[:, :, a], (up - um) / 2e-5, rtol=1e-4, atol=1e-3)
        np.testing.assert_allclose(dr[:, a], (rp - rm) / 2e-5, rtol=1e-4, atol=1e-3)


def test_plane_pose_through_a_fisheye_recovers_the_pose_and_pinhole_is_unchanged():
    cam = _overhead()
    pts = _floor_points(60)
    px = cam.project(pts)
    rvec, tvec = plane_pose(K, D, pts, px, model="fisheye")
    np.testing.assert_allclose(rvec, cam.rvec, atol=1e-9)
    np.testing.assert_allclose(tvec, cam.tvec, atol=1e-9)
    noisy = px + np.random.default_rng(1).normal(0, 0.5, px.shape)
    rvec, tvec = plane_pose(K, D, pts, noisy, model="fisheye")
    cov = pose_covariance(K, D, pts, noisy, rvec, tvec, model="fisheye")
    z = (np.r_[rvec, tvec] - np.r_[cam.rvec, cam.tvec]) / np.sqrt(np.diag(cov))
    assert np.abs(z).max() < 4.0
    # the pinhole path: exactly OpenCV's IPPE then LM, as before the lens models
    pin = CameraModel(K, np.array([-0.1, 0.02, 0.001, 0.0, 0.0]), W, H, cam.rvec, cam.tvec)
    ppx = pin.project(pts)
    ok, r0, t0 = cv2.solvePnP(pts.reshape(-1, 1, 3), ppx.reshape(-1, 1, 2), K, pin.distortion,
                              flags=cv2.SOLVEPNP_IPPE)
    r0, t0 = cv2.solvePnPRefineLM(pts.reshape(-1, 1, 3), ppx.reshape(-1, 1, 2), K,
                                  pin.distortion, r0, t0)
    r1, t1 = plane_pose(K, pin.distortion, pts, ppx)
    assert ok and np.array_equal(r1, r0.ravel()) and np.array_equal(t1, t0.ravel())


def test_tag_corners_seen_through_a_fisheye_map_to_the_floor_within_a_few_tenths_of_a_mm():
    cam = _overhead()
    rng = np.random.default_rng(2)
    centres = np.array([(x, y) for x in np.arange(0.2, 4.0, 0.5) for y in np.arange(0.2, 4.0, 0.5)])
    offs = 0.08 * np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]])
    floor = np.column_stack([(centres[:, None] + offs).reshape(-1, 2), np.zeros(4 * len(centres))])
    image = cam.project(floor) + rng.normal(0, 0.1, (len(floor), 2))
    corners = CornerSet(image, floor, np.repeat(np.arange(len(centres)), 4))
    rect = rectify_with_camera(corners, cam.with_pose(None, None), "synthetic")
    assert rect.camera.model == "fisheye"
    assert rect.rms_px < 0.2 and rect.n_outliers == 0
    ball = np.array([[1.3, 2.7, 0.0335], [3.6, 0.5, 0.0335]])
    back = rect.camera.pixels_to_plane(cam.project(ball), 0.0335)
    assert 1e3 * np.abs(back - ball).max() < 0.3


def _board_views(cam: CameraModel, n_views: int, seed: int):
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(9) * 0.04, np.arange(6) * 0.04)
    board = np.column_stack([gx.ravel() - 0.16, gy.ravel() - 0.1, np.zeros(gx.size)])
    obj, img = [], []
    while len(obj) < n_views:
        axis = rng.uniform(0, 2 * np.pi)
        R = cv2.Rodrigues(np.radians(rng.uniform(15, 50)) * np.array([np.cos(axis),
                                                                      np.sin(axis), 0.0]))[0]
        ray = np.r_[rng.uniform(-1.4, 1.4), rng.uniform(-0.7, 0.7), 1.0]
        posed = cam.with_pose(cv2.Rodrigues(R)[0].ravel(), ray * rng.uniform(0.35, 0.6))
        px = posed.project(board)
        if ((px > 0) & (px < [cam.width, cam.height])).all():
            obj.append(board)
            img.append(px + rng.normal(0, 0.15, px.shape))
    return obj, img


def test_fisheye_calibration_recovers_the_intrinsics_with_honest_sigmas():
    truth = CameraModel(np.array([[500.0, 0, 645.0], [0, 500.0, 355.0], [0, 0, 1]]), D, 1280,
                        720, model="fisheye")
    obj, img = _board_views(truth, 12, seed=4)
    cal = calibrate_views(obj, img, (1280, 720), "fisheye")
    k = cal.camera.camera_matrix
    assert cal.camera.model == "fisheye" and cal.camera.distortion.shape == (4,)
    assert k[0, 0] == pytest.approx(500.0, rel=0.003) and k[1, 1] == pytest.approx(500.0, rel=0.003)
    assert np.hypot(k[0, 2] - 645.0, k[1, 2] - 355.0) < 2.0
    assert 0.1 < cal.rms_px < 0.25 and not cal.dropped
    for name, value, true in (("fx", k[0, 0], 500.0), ("cx", k[0, 2], 645.0),
                              ("cy", k[1, 2], 355.0), ("k1", cal.camera.distortion[0], D[0])):
        assert 0 < cal.sigma[name] and abs(value - true) < 4 * cal.sigma[name], name
    notes = calibration_notes(cal)
    assert notes["calibration_model"] == "fisheye" and notes["distortion_sigma"].shape == (1, 4)


def test_the_fisheye_preset_renders_through_the_action_camera_lens():
    cfg = preset("fisheye")
    cam = overhead_camera(cfg.overhead)
    assert cam.model == "fisheye" and cam.distortion.tolist() == list(KS)
    assert cfg.overhead.width == 1920 and cam.camera_matrix[0, 0] == F
    # the farthest corner (the principal point is off the centre) sees 75 degrees off the axis
    assert 2 * np.degrees(np.arctan(max_normalised_radius(cam))) == pytest.approx(150.1, abs=0.2)


def test_simulate_and_annotate_calibrate_through_a_fisheye_lens(tmp_path, capsys):
    from clitools import assert_schema, invoke

    from hitme.camerafile import load_camera

    res = invoke("simulate", ["calibration", "-o", tmp_path, "--seed", 3, "--views", 10,
                              "--size", "480x360", "--lens", "fisheye", "--json"], capsys)
    assert res.code == 0, res.err
    sim = __import__("json").loads(res.out)
    assert_schema("simulate-calibration", sim)
    true_cam = load_camera(tmp_path / "camera_true.yaml")
    assert sim["lens"] == true_cam.model == "fisheye" and len(sim["distortion"]) == 4
    res = invoke("annotate", ["calibrate", tmp_path / "board.mp4", "--board",
                              "charuco:9x6:0.04:0.03", "--model", "fisheye", "-o",
                              tmp_path / "cam.yaml", "--json"], capsys)
    assert res.code == 0, res.err
    doc = __import__("json").loads(res.out)
    assert_schema("annotate-calibrate", doc)
    cam, truth = load_camera(tmp_path / "cam.yaml"), true_cam.camera_matrix
    assert cam.model == "fisheye" and doc["model"] == "fisheye" and len(doc["distortion"]) == 4
    assert "distortion_model: fisheye" in (tmp_path / "cam.yaml").read_text()
    assert cam.camera_matrix[0, 0] == pytest.approx(truth[0, 0], rel=0.01)
    assert np.hypot(*(cam.camera_matrix[:2, 2] - truth[:2, 2])) < 3.0
    assert set(doc["sigma"]) == {"fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"}


def test_track_run_honours_a_fisheye_file_only_through_the_undistorted_model(tmp_path, capsys):
    from clitools import assert_refused, invoke, snapshot

    from hitme.camerafile import save_camera
    from track.pinhole import PositionModel, ball_positions

    cam = CameraModel(np.array([[300.0, 0, 319.5], [0, 300.0, 239.5], [0, 0, 1]]), D, 640, 480,
                      model="fisheye")
    path = tmp_path / "fish.yaml"
    save_camera(path, cam)
    sample = __import__("pathlib").Path(__file__).resolve().parents[1] / "data" / "sample"
    before = snapshot(tmp_path)
    assert_refused(invoke("track", ["run", sample / "webcam.mp4", "--camera", path, "-o",
                                    tmp_path / "run.csv"], capsys),
                   str(path), "a fisheye lens needs --position-model undistorted",
                   before=before, folders=(tmp_path,))
    # through the undistorted model the range is the lens's: a ball 2 m away 20 deg off axis
    ray = np.array([np.sin(np.radians(20)), 0.0, np.cos(np.radians(20))])
    uv, r = cam.with_pose(np.zeros(3), np.zeros(3)).sphere_image((2.0 * ray)[None], 0.0335)
    p = ball_positions(uv[:, 0], uv[:, 1], r, model=PositionModel.UNDISTORTED, camera=cam,
                       ball_diameter_m=0.067)
    assert np.linalg.norm(p) == pytest.approx(2.0, rel=0.01)


def test_grid_survey_through_a_fisheye_lens_finds_where_the_tags_lie():
    from test_grid_survey import _laid, _rigid_removed, _views

    from grid.survey import survey_grid
    from hitme.gridlayout import layout_grid
    from simulate.cameras import look_at_rotation

    rng = np.random.default_rng(4)
    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    laid, d_true, _ = _laid(spec, rng)
    Kf = np.array([[450.0, 0, 639.5], [0, 450.0, 479.5], [0, 0, 1]])
    cams = []
    for dx, dy in ((0, 0), (0.3, -0.2), (-0.3, 0.2)):
        centre = np.array([1.5 + dx, 1.4 + dy, 2.2])
        R = look_at_rotation(centre, np.array([1.5, 1.5, 0.0]))
        cams.append(CameraModel(Kf, D, 1280, 960, cv2.Rodrigues(R)[0].ravel(), -R @ centre,
                                model="fisheye"))
    result = survey_grid(spec, cams[0], _views(spec, laid, cams, rng))
    assert result.n_views == 3 and len(result.ids) == len(spec.tag_corners_m()[0])
    centres = spec.tag_corners_m()[1].mean(axis=1)
    ct = centres - centres.mean(axis=0)
    true = _rigid_removed(d_true)
    w = np.sum(ct[:, 0] * true[:, 1] - ct[:, 1] * true[:, 0]) / np.sum(ct**2)
    err = result.displacement_m - (true - w * np.c_[-ct[:, 1], ct[:, 0]])
    assert 1e3 * np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.15
    assert result.rms_px == pytest.approx(0.03, rel=0.2)

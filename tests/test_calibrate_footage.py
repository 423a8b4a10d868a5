"""annotate calibrate on simulated footage (against the simulator's exact camera), grid board,
simulate calibration, and their refusals."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from clitools import assert_refused, assert_schema, invoke, snapshot

from hitme.camerafile import load_camera
from hitme.charuco import CharucoBoard, parse_board
from simulate.calibration import CalibrationFootage, plan_footage, write_footage

BOARD = "charuco:9x6:0.04:0.03"


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calib")
    plan = plan_footage(5, 480, 360, 10)
    write_footage(folder, plan, samples=2)
    return folder, plan


def test_calibration_from_a_video_recovers_the_exact_camera(footage, capsys):
    folder, plan = footage
    res = invoke("annotate", ["calibrate", folder / "board.mp4", "--board", BOARD,
                              "-o", folder / "cam.yaml", "--json"], capsys)
    assert res.code == 0, res.err
    doc = json.loads(res.out)
    assert_schema("annotate-calibrate", doc)
    truth, cam = plan.camera.camera_matrix, load_camera(folder / "cam.yaml").camera_matrix
    # two of the ten poses are too oblique or too far out for 480x360 pixels
    assert doc["searched"] == 10 and doc["views"] == doc["found"] == 8
    assert not doc["dropped_views"]
    assert doc["rms_px"] < 0.3
    assert cam[0, 0] == pytest.approx(truth[0, 0], rel=0.005)       # fx within 0.5 %
    assert cam[1, 1] == pytest.approx(truth[1, 1], rel=0.005)
    assert np.hypot(*(cam[:2, 2] - truth[:2, 2])) < 3.0               # principal point, px
    assert 0 < doc["sigma"]["fx"] < 0.01 * truth[0, 0]
    assert len(doc["view_errors_px"]) == 8 and all(k.startswith("frame ")
                                                   for k in doc["view_errors_px"])
    text = invoke("annotate", ["calibrate", folder / "board.mp4", "--board", BOARD,
                               "-o", folder / "cam2.yaml", "--model", "pinhole8"], capsys)
    assert text.code == 0 and re.search(r"^  k6 .* \+- ", text.out, re.MULTILINE)
    assert load_camera(folder / "cam2.yaml").distortion.shape == (8,)
    # Without --readout the file states none, and the user is told what that costs.
    assert load_camera(folder / "cam2.yaml").rolling_shutter_readout_s is None
    assert "states no rolling-shutter readout" in text.err and "--readout 0" in text.err


def test_the_stated_readout_is_written_to_the_camera_file(footage, capsys):
    folder, _ = footage
    res = invoke("annotate", ["calibrate", folder / "board.mp4", "--board", BOARD,
                              "--readout", 0, "-o", folder / "gs.yaml"], capsys)
    assert res.code == 0 and "readout" not in res.err
    assert load_camera(folder / "gs.yaml").rolling_shutter_readout_s == 0.0
    res = invoke("annotate", ["calibrate", folder / "board.mp4", "--board", BOARD,
                              "--readout", 0.028, "-o", folder / "rs.yaml"], capsys)
    assert load_camera(folder / "rs.yaml").rolling_shutter_readout_s == pytest.approx(0.028)


@pytest.mark.parametrize("value", ["-0.01", "nan", "2", "0.6"])  # 0.6: over the 2 fps interval
def test_a_bad_readout_is_refused(footage, tmp_path, capsys, value):
    folder, _ = footage
    before = snapshot(tmp_path)
    res = invoke("annotate", ["calibrate", folder / "board.mp4", "--board", BOARD,
                              "--readout", value, "-o", tmp_path / "cam.yaml"], capsys)
    assert_refused(res, "--readout", before=before, folders=(tmp_path,))


def test_one_board_pose_filmed_again_and_again_is_refused(tmp_path, capsys):
    plan = plan_footage(6, 480, 360, 1)
    # the board facing the camera, 0.6 m away, slightly tilted; four copies of that view
    tvec = np.array([-0.18, -0.12, 0.6]) + np.array([[0.0, 0, 0], [0.002, 0, 0], [0, 0.002, 0],
                                                     [0, 0, 0.003]])
    rvec = np.repeat([[0.05, -0.03, 0.0]], 4, axis=0)
    same = CalibrationFootage(plan.camera, plan.board, rvec, tvec)
    write_footage(tmp_path, same, samples=1)
    before = snapshot(tmp_path)
    res = invoke("annotate", ["calibrate", tmp_path / "board.mp4", "--board", BOARD,
                              "-o", tmp_path / "cam.yaml"], capsys)
    assert_refused(res, "board.mp4", "nearly the same direction", "fx = ", "+-", "tilted",
                   before=before, folders=(tmp_path,))


@pytest.mark.parametrize(("args", "names"), [
    (["--board", BOARD, "--grid", "g.json"], ["exactly one of --board and --grid"]),
    ([], ["exactly one of --board and --grid"]),
    (["--board", "charuco:9x6:0.04:0.05"], ["--board", "marker"]),
    (["--board", "charuco:9x6:40:30"], ["--board", "metres"]),
    (["--board", "chessboard:9x6"], ["--board", "COLSxROWS"]),
])
def test_bad_board_options_are_refused(tmp_path, capsys, args, names):
    (tmp_path / "a.png").write_bytes(b"")
    before = snapshot(tmp_path)
    res = invoke("annotate", ["calibrate", tmp_path / "a.png", *args, "-o",
                              tmp_path / "cam.yaml"], capsys)
    assert_refused(res, *names, before=before, folders=(tmp_path,))


def test_an_unreadable_image_and_an_existing_output_are_refused(footage, tmp_path, capsys):
    folder, _ = footage
    (tmp_path / "a.png").write_text("not an image")
    before = snapshot(tmp_path)
    res = invoke("annotate", ["calibrate", tmp_path / "a.png", "--board", BOARD, "-o",
                              tmp_path / "cam.yaml"], capsys)
    assert_refused(res, "a.png", "not a readable image", before=before, folders=(tmp_path,))
    (tmp_path / "cam.yaml").write_text("mine")
    before = snapshot(tmp_path)
    res = invoke("annotate", ["calibrate", folder / "board.mp4", "--board", BOARD, "-o",
                              tmp_path / "cam.yaml"], capsys)
    assert_refused(res, "cam.yaml", before=before, folders=(tmp_path,))


def test_grid_board_writes_a_true_scale_pdf(tmp_path, capsys):
    res = invoke("grid", ["board", "--board", "charuco:7x5:0.04:0.03", "-o",
                          tmp_path / "board.pdf", "--json"], capsys)
    assert res.code == 0, res.err
    assert json.loads(res.out)["corners"] == 24
    assert_schema("grid-board", json.loads(res.out))
    box = re.search(rb"MediaBox \[ 0 0 ([\d.]+) ([\d.]+) \]", (tmp_path / "board.pdf").read_bytes())
    # 28 x 20 cm board, 15 mm margins, a 2 cm label band: 31 x 25 cm in points
    assert float(box[1]) == pytest.approx(31.0 / 2.54 * 72, abs=0.01)
    assert float(box[2]) == pytest.approx(25.0 / 2.54 * 72, abs=0.01)
    before = snapshot(tmp_path)
    res = invoke("grid", ["board", "--board", "charuco:7x5:0.04:0.03", "-o",
                          tmp_path / "board.pdf"], capsys)
    assert_refused(res, "board.pdf", before=before, folders=(tmp_path,))
    res = invoke("grid", ["board", "--board", "charuco:30x20:0.01:0.007:4x4_50", "-o",
                          tmp_path / "b2.pdf"], capsys)
    assert_refused(res, "--board", "300 markers", before=before, folders=(tmp_path,))


def test_board_specification():
    b = parse_board("charuco:9x6:0.04:0.03:6x6_250")
    assert b == CharucoBoard(9, 6, 0.04, 0.03, "6x6_250") and b.size_m == (0.36, 0.24)
    assert b.corners_m().shape == (40, 3)
    np.testing.assert_allclose(b.corners_m()[1], [0.08, 0.04, 0.0])


def test_calibration_from_the_tag_grid_pages(tmp_path, capsys):
    """Images of a printed grid sheet (grid.floor's texture) tilted before an ideal camera."""
    import cv2

    from grid import floor
    from hitme.gridfile import save_grid
    from hitme.gridlayout import layout_grid

    K = np.array([[520.0, 0.0, 318.0], [0.0, 520.0, 242.0], [0.0, 0.0, 1.0]])  # noqa: N806
    spec = layout_grid(1.2, 4, tag_size_m=0.12, tag_every=1)
    texture, p = floor.floor_texture(spec, 400)
    gray = cv2.cvtColor(texture, cv2.COLOR_RGB2GRAY)
    M = np.array([[1 / p, 0, 0.5 / p], [0, -1 / p, 1.2 - 0.5 / p], [0, 0, 1]])  # noqa: N806
    paths = []
    for n, (rv, tv) in enumerate([([2.6, 0.1, 0.1], [-0.6, 0.5, 1.6]),
                                  ([2.4, -0.3, 0.2], [-0.5, 0.6, 1.5]),
                                  ([2.8, 0.3, -0.2], [-0.7, 0.4, 1.7]),
                                  ([2.5, 0.2, 0.4], [-0.6, 0.7, 1.6])]):
        R = cv2.Rodrigues(np.array(rv))[0]  # noqa: N806
        H = K @ np.column_stack([R[:, 0], R[:, 1], tv]) @ M  # noqa: N806
        paths.append(tmp_path / f"view{n}.png")
        cv2.imwrite(str(paths[-1]), cv2.warpPerspective(gray, H, (640, 480), flags=cv2.INTER_AREA,
                                                        borderValue=128))
    save_grid(tmp_path / "grid.json", spec)
    res = invoke("annotate", ["calibrate", *paths, "--grid", tmp_path / "grid.json", "-o",
                              tmp_path / "cam.yaml", "--json"], capsys)
    assert res.code == 0, res.err
    doc = json.loads(res.out)
    k = np.array(doc["camera_matrix"])
    assert doc["views"] == 4 and set(doc["view_errors_px"]) == {str(p) for p in paths}
    assert k[0, 0] == pytest.approx(520.0, rel=0.01)
    assert np.hypot(k[0, 2] - 318.0, k[1, 2] - 242.0) < 4.0


def test_simulate_calibration_writes_the_footage_and_its_exact_camera(tmp_path, capsys):
    res = invoke("simulate", ["calibration", "-o", tmp_path / "cal", "--seed", 2, "--views", 3,
                              "--size", "160x120", "--json"], capsys)
    assert res.code == 0, res.err
    doc = json.loads(res.out)
    assert_schema("simulate-calibration", doc)
    assert sorted(p.name for p in (tmp_path / "cal").iterdir()) == [
        "board.mp4", "camera_true.yaml", "poses.csv"]
    np.testing.assert_allclose(load_camera(tmp_path / "cal" / "camera_true.yaml").camera_matrix,
                               doc["camera_matrix"])
    before = snapshot(tmp_path)
    res = invoke("simulate", ["calibration", "-o", tmp_path / "other", "--seed", -1], capsys)
    assert_refused(res, "--seed", before=before, folders=(tmp_path,))

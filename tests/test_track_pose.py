"""track pose: the robot camera's pose from one view of the tag grid, against the simulator's
exact pose (data/sample/webcam_camera.yaml), and its refusals."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from clitools import assert_refused, assert_schema, invoke, snapshot
from conftest import REPO

from hitme.camerafile import load_camera

SAMPLE = REPO / "data/sample"


@pytest.mark.parametrize("frame", [0, 40])
def test_pose_of_the_simulated_webcam_matches_the_exact_pose(tmp_path, capsys, frame):
    res = invoke("track", ["pose", SAMPLE / "webcam.mp4", "--frame", frame, "--grid",
                           SAMPLE / "grid.json", "--camera", SAMPLE / "webcam_camera.yaml",
                           "-o", tmp_path / "posed.yaml", "--json"], capsys)
    assert res.code == 0, res.err
    doc = json.loads(res.out)
    assert_schema("track-pose", doc)
    truth, posed = load_camera(SAMPLE / "webcam_camera.yaml"), load_camera(tmp_path / "posed.yaml")
    np.testing.assert_allclose(posed.camera_matrix, truth.camera_matrix)
    err_m = posed.centre_g() - truth.centre_g()
    assert np.linalg.norm(err_m) < 2e-3                              # centre within 2 mm
    assert np.all(np.abs(err_m) < 3 * np.asarray(doc["centre_sigma_m"]))
    dR = posed.rotation() @ truth.rotation().T
    assert np.degrees(np.linalg.norm(cv2.Rodrigues(dR)[0])) < 0.2     # orientation, deg
    assert doc["tags"] >= 2 and doc["rms_px"] < 1.0
    yaw, pitch, roll = truth.robot_pose().angles_rad()
    np.testing.assert_allclose(doc["angles_deg"], np.degrees([yaw, pitch, roll]), atol=0.2)


def test_no_tags_in_view_and_a_wrong_image_size_are_refused(tmp_path, capsys):
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((480, 640), 128, np.uint8))
    cv2.imwrite(str(tmp_path / "small.png"), np.full((240, 320), 128, np.uint8))
    before = snapshot(tmp_path)
    common = ["--grid", SAMPLE / "grid.json", "--camera", SAMPLE / "webcam_camera.yaml",
              "-o", tmp_path / "posed.yaml"]
    res = invoke("track", ["pose", tmp_path / "blank.png", *common], capsys)
    assert_refused(res, "blank.png", "0 tag(s)", before=before, folders=(tmp_path,))
    res = invoke("track", ["pose", tmp_path / "small.png", *common], capsys)
    assert_refused(res, "webcam_camera.yaml", "640x480", "320x240", before=before,
                   folders=(tmp_path,))


def test_o_dash_writes_the_posed_camera_file_to_stdout_and_nothing_else(tmp_path, capsys,
                                                                        monkeypatch):
    """``-o -``: the same bytes a file gets, on stdout; the summary goes to stderr."""
    monkeypatch.chdir(tmp_path)
    args = ["pose", SAMPLE / "webcam.mp4", "--grid", SAMPLE / "grid.json",
            "--camera", SAMPLE / "webcam_camera.yaml"]
    piped = invoke("track", [*args, "-o", "-"], capsys)
    assert piped.code == 0, piped.err
    assert list(tmp_path.iterdir()) == []
    assert "camera centre on G" in piped.err
    filed = invoke("track", [*args, "-o", tmp_path / "posed.yaml"], capsys)
    assert filed.code == 0 and (tmp_path / "posed.yaml").read_text() == piped.out
    before = snapshot(tmp_path)
    refused = invoke("track", [*args, "-o", "-", "--json"], capsys)
    assert_refused(refused, "-o -", "--json", before=before, folders=(tmp_path,))

"""simulate calibration --video-s: a hand-held board video, and annotate calibrate from it."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from clitools import assert_refused, assert_schema, invoke, snapshot

from hitme.camerafile import load_camera
from simulate.board_video import HOLD_FRACTION, SECONDS_PER_POSE, plan_path
from simulate.calibration import DEFAULT_BOARD, plan_footage

BOARD = "charuco:9x6:0.04:0.03"


def test_the_board_path_is_continuous_and_held_at_each_pose():
    camera = plan_footage(2, 640, 360, 3).camera
    path = plan_path(np.random.default_rng(2), camera, DEFAULT_BOARD, 6.0)
    assert len(path.key_t_s) == 5 and path.key_t_s[-1] == 6.0
    rv, tv = path.poses(path.key_t_s)
    np.testing.assert_allclose(rv, path.key_rvecs, atol=1e-12)
    np.testing.assert_allclose(tv, path.key_tvecs, atol=1e-12)
    # held for HOLD_FRACTION of each interval, then moved with no jump: at 1 ms steps the
    # board never moves more than 2 mm, and it leaves and arrives at rest
    t = np.arange(0.0, 6.0, 0.001)
    _, tv = path.poses(t)
    step = np.linalg.norm(np.diff(tv, axis=0), axis=1)
    assert step.max() < 0.002
    hold = t < HOLD_FRACTION * SECONDS_PER_POSE - 1e-3
    assert np.all(step[hold[:-1]] == 0) and step[~hold[:-1]].max() > 0


@pytest.fixture(scope="module")
def board_video(tmp_path_factory):
    from hitme.cli import run
    from simulate.cli import cli

    folder = tmp_path_factory.mktemp("video")
    assert run(cli, "simulate", ["calibration", "-o", str(folder), "--seed", "2",
                                 "--video-s", "4", "--size", "640x360"]) == 0
    return folder


def test_a_short_board_video_calibrates_within_the_targets(board_video, tmp_path, capsys):
    poses = pd.read_csv(board_video / "poses.csv")
    assert list(poses.columns[:2]) == ["frame", "t_s"] and len(poses) == 121
    np.testing.assert_allclose(poses["t_s"], np.arange(121) / 30.0, atol=1e-12)
    res = invoke("annotate", ["calibrate", board_video / "board.mp4", "--board", BOARD,
                              "-o", tmp_path / "cam.yaml", "--json"], capsys)
    assert res.code == 0, res.err
    doc = json.loads(res.out)
    # measured: the board found in 114 of 121 frames (the rest blurred or cut off), 40
    # well-spread views kept
    assert doc["searched"] == 121 and doc["found"] >= 100 and doc["views"] >= 35
    truth = load_camera(board_video / "camera_true.yaml").camera_matrix
    got = load_camera(tmp_path / "cam.yaml").camera_matrix
    # the targets (a 30 s 1080p video): focal length within 0.3 %, principal point
    # within 2 px; measured here at 640x360 from 4 s: 0.05 % and 1.6 px (σ(cx) 1.5 px)
    assert got[0, 0] == pytest.approx(truth[0, 0], rel=0.003)
    assert got[1, 1] == pytest.approx(truth[1, 1], rel=0.003)
    assert np.hypot(*(got[:2, 2] - truth[:2, 2])) < 2.0


def test_the_video_summary_follows_its_schema(tmp_path, capsys):
    res = invoke("simulate", ["calibration", "-o", tmp_path / "v", "--video-s", "0.5",
                              "--size", "160x96", "--json"], capsys)
    assert res.code == 0, res.err
    doc = json.loads(res.out)
    assert_schema("simulate-calibration", doc)
    assert doc["video_s"] == 0.5 and doc["views"] is None
    assert len(pd.read_csv(tmp_path / "v" / "poses.csv")) == 16


@pytest.mark.parametrize(("args", "names"), [
    (["--preset", "hd"], ["--preset", "--video-s"]),
    (["--config", "x.toml"], ["--config", "--preset"]),
    (["--video-s", "0"], ["--video-s"]),
    (["--video-s", "601"], ["--video-s", "600"]),
    (["--video-s", "2", "--preset", "phone"], ["--preset", "rolling shutter"]),
])
def test_bad_video_options_are_refused(tmp_path, capsys, args, names):
    before = snapshot(tmp_path)
    res = invoke("simulate", ["calibration", "-o", tmp_path / "out", *args], capsys)
    assert_refused(res, *names, before=before, folders=(tmp_path,))

"""``track run`` end to end on small synthetic videos, and the command line's bad-input paths."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from hitme.camerafile import save_camera
from hitme.cli import run as run_cli
from hitme.errors import VideoError
from track.calibrate import pinhole_camera
from track.cli import cli
from track.errors import NoBallError
from track.histogram import save_histogram
from track.pipeline import FilterKind, TrackerConfig, track_video
from track.synthetic import ball_video, render_disc, train_on_discs, write_video

F_PX = 400.0
SIZE = (320, 240)


@pytest.fixture(scope="module")
def hist():
    return train_on_discs()


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A ball thrown toward the camera, filmed at a variable frame rate with one dropped frame."""
    rng = np.random.default_rng(11)
    n = 20
    dt = 1 / 30 + rng.uniform(-0.006, 0.006, n - 1)
    dt[10] += 1 / 30                                  # a dropped frame
    t = 0.5 + np.concatenate([[0.0], np.cumsum(dt)])
    tt = t - t[0]
    v0 = np.array([0.4, -1.0, 3.5])
    p = np.array([-0.3, 2.2, -0.3]) + tt[:, None] * v0 + 0.5 * tt[:, None] ** 2 * [0, 0, -9.81]
    v = v0 + tt[:, None] * np.array([0, 0, -9.81])
    folder = tmp_path_factory.mktemp("flight")
    path = folder / "webcam.mp4"
    circles = ball_video(path, p, t, focal_px=F_PX, size_wh=SIZE, shading=0.0)
    camera_file = folder / "camera.yaml"
    save_camera(camera_file, pinhole_camera(F_PX, *SIZE))
    return {"video": path, "camera": camera_file, "t": t, "p": p, "v": v, "circles": circles}


def _errors(run: pd.DataFrame, flight) -> tuple[np.ndarray, np.ndarray]:
    idx = np.searchsorted(flight["t"], run["t_s"].to_numpy() - 1e-6)
    pos = np.linalg.norm(run[["x_m", "y_m", "z_m"]].to_numpy() - flight["p"][idx], axis=1)
    vel = np.linalg.norm(run[["vx_mps", "vy_mps", "vz_mps"]].to_numpy() - flight["v"][idx], axis=1)
    return pos, vel


def test_run_csv_has_the_contract_columns_and_real_timestamps(flight, hist):
    res = track_video(flight["video"], hist, TrackerConfig(), pinhole_camera(F_PX, *SIZE))
    assert list(res.run.columns) == ["t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"]
    assert res.frames_searched == len(flight["t"])
    # every row's time is a frame's presentation time (1/90000 s), never index / fps
    expected = np.round(flight["t"] * 90000) / 90000
    assert np.all(np.min(np.abs(res.run["t_s"].to_numpy()[:, None] - expected[None, :]),
                         axis=1) < 1e-9)
    assert len(res.run) == len(flight["t"]) - 1           # eq. 9 needs two frames


def test_positions_in_frame_p_match_truth(flight, hist):
    res = track_video(flight["video"], hist, TrackerConfig(), pinhole_camera(F_PX, *SIZE))
    raw = res.detections[["x_m", "y_m", "z_m"]].to_numpy()
    truth = flight["p"][res.detections["frame"].to_numpy()]
    rel = np.linalg.norm(raw - truth, axis=1) / truth[:, 1]
    assert np.median(rel) < 0.08          # the Hough radius is good to ~1 px of 15-30
    pos, _ = _errors(res.run, flight)
    assert np.median(pos) < 0.12


def test_gravity_option_beats_the_paper_velocity(flight, hist):
    cam = pinhole_camera(F_PX, *SIZE)
    paper = track_video(flight["video"], hist, TrackerConfig(), cam)
    grav = track_video(flight["video"], hist, TrackerConfig(filter=FilterKind.GRAVITY), cam)
    smooth = track_video(flight["video"], hist,
                         TrackerConfig(filter=FilterKind.GRAVITY, smooth=True), cam)
    _, v_paper = _errors(paper.run, flight)
    _, v_grav = _errors(grav.run, flight)
    _, v_smooth = _errors(smooth.run, flight)
    assert v_grav.mean() * 2 < v_paper.mean()
    assert v_smooth.mean() < v_grav.mean()


def test_diameter_scales_the_positions(flight, hist):
    cam = pinhole_camera(F_PX, *SIZE)
    a = track_video(flight["video"], hist, TrackerConfig(), cam).detections
    b = track_video(flight["video"], hist, TrackerConfig(ball_diameter_m=0.067), cam).detections
    np.testing.assert_allclose(b["y_m"], a["y_m"] * 0.067 / 0.17)


def test_no_ball_reports_frames_searched(tmp_path, hist):
    blank = [np.full((120, 160, 3), 90, np.uint8)] * 5
    path = tmp_path / "empty.mp4"
    write_video(path, blank, np.arange(5) / 30)
    with pytest.raises(NoBallError, match="5 frames searched") as err:
        track_video(path, hist, TrackerConfig(focal_px=(300.0, 300.0)))
    assert err.value.frames_searched == 5
    res = track_video(path, hist, TrackerConfig(focal_px=(300.0, 300.0)), allow_empty=True)
    assert len(res.run) == 0 and list(res.run.columns)[:4] == ["t_s", "x_m", "y_m", "z_m"]


def test_unreadable_video(tmp_path, hist):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00not a video" * 100)
    with pytest.raises(VideoError, match="junk.mp4"):
        track_video(junk, hist, TrackerConfig(focal_px=(300.0, 300.0)))


# --------------------------------------------------------------------------- command line


def _cli(argv, capsys):
    code = run_cli(cli, "track", argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_run_writes_run_csv(flight, hist, tmp_path, capsys):
    hfile = tmp_path / "ball.npz"
    save_histogram(hfile, hist)
    out = tmp_path / "run.csv"
    code, stdout, _ = _cli(["run", str(flight["video"]), "--camera", str(flight["camera"]),
                            "--histogram", str(hfile), "-o", str(out), "--json",
                            "--detections", str(tmp_path / "det.csv")], capsys)
    assert code == 0
    assert '"frames_searched": 20' in stdout
    table = pd.read_csv(out)
    assert list(table.columns) == ["t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"]
    assert len(table) == 19
    # no silent overwrite
    code, _, err = _cli(["run", str(flight["video"]), "--camera", str(flight["camera"]),
                         "--histogram", str(hfile), "-o", str(out)], capsys)
    assert code == 2 and "refusing to overwrite" in err


def test_cli_bad_inputs_exit_2_with_one_line(tmp_path, hist, capsys):
    hfile = tmp_path / "ball.npz"
    save_histogram(hfile, hist)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"garbage" * 50)
    code, _, err = _cli(["run", str(junk), "--focal-px", "300", "--histogram", str(hfile),
                         "-o", str(tmp_path / "a.csv")], capsys)
    assert code == 2 and "junk.mp4" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "a.csv").exists()

    bad = tmp_path / "bad.npz"
    np.savez(bad, backprojection_ycrcb=np.ones((4, 20, 21), np.float32),
             check_hsv=np.ones((16, 16), np.float32), check_threshold=np.float64(1))
    video = tmp_path / "v.mp4"
    write_video(video, [render_disc((160, 120), (80.0, 60.0), 20.0)] * 3, np.arange(3) / 30)
    code, _, err = _cli(["run", str(video), "--focal-px", "300", "--histogram", str(bad),
                         "-o", str(tmp_path / "b.csv")], capsys)
    assert code == 2 and "shape (4, 20, 21)" in err and len(err.strip().splitlines()) == 1

    empty = tmp_path / "e.mp4"
    write_video(empty, [np.full((120, 160, 3), 90, np.uint8)] * 4, np.arange(4) / 30)
    code, _, err = _cli(["run", str(empty), "--focal-px", "300", "--histogram", str(hfile),
                         "-o", str(tmp_path / "c.csv")], capsys)
    assert code == 2 and "4 frames searched" in err
    assert not (tmp_path / "c.csv").exists()
    code, _, err = _cli(["run", str(empty), "--focal-px", "300", "--histogram", str(hfile),
                         "-o", str(tmp_path / "c.csv"), "--allow-empty"], capsys)
    assert code == 0 and "warning" in err
    assert list(pd.read_csv(tmp_path / "c.csv").columns)[:4] == ["t_s", "x_m", "y_m", "z_m"]

    code, _, err = _cli(["run", str(video), "--histogram", str(hfile),
                         "-o", str(tmp_path / "d.csv")], capsys)
    assert code == 2 and "--focal-px" in err


def test_cli_train_histogram_and_calibrate_ball(tmp_path, capsys):
    import cv2

    img = render_disc((200, 160), (100.0, 80.0), 30.0, shading=0.0)
    mask = np.zeros((160, 200), np.uint8)
    cv2.circle(mask, (100, 80), 28, 255, -1)
    cv2.imwrite(str(tmp_path / "ball.png"), img)
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    code, stdout, _ = _cli(["train-histogram", str(tmp_path / "ball.png"), "--masks",
                            str(tmp_path / "mask.png"), "-o", str(tmp_path / "h.npz"),
                            "--json"], capsys)
    assert code == 0 and "check_threshold" in stdout
    # the ball's radius is 30 px: at 2 m depth a 0.17 m ball means f = 2 * 60 / 0.17
    code, stdout, _ = _cli(["calibrate", "ball", str(tmp_path / "ball.png"), "--depth-m", "2.0",
                            "--histogram", str(tmp_path / "h.npz"), "--json",
                            "-o", str(tmp_path / "cam.yaml")], capsys)
    assert code == 0
    import json

    f = json.loads(stdout)["focal_px"]
    assert f == pytest.approx(2 * 2.0 * 30.0 / 0.17, rel=0.06)   # Hough radius to ~1 px
    assert (tmp_path / "cam.yaml").exists()
    code, _, err = _cli(["train-histogram", str(tmp_path / "ball.png"), "--masks",
                         str(tmp_path / "mask.png"), "--masks", str(tmp_path / "mask.png"),
                         "-o", str(tmp_path / "h2.npz")], capsys)
    assert code == 2 and "1 images but 2 masks" in err


def test_cli_fit_focal_round_trip(tmp_path, capsys):
    from track.pinhole import FocalCurves

    truth = FocalCurves()
    r = np.linspace(20.0, 44.0, 24)
    y = 0.17 * truth.depth(r) / r
    xp = np.linspace(-250, 250, 24)
    zp = np.linspace(200, -200, 24)
    table = pd.DataFrame({"u_px": 320 + xp, "v_px": 240 - zp, "r_px": r,
                          "x_m": y * xp / truth.lateral(xp), "y_m": y,
                          "z_m": y * zp / truth.lateral(zp)})
    table.to_csv(tmp_path / "m.csv", index=False)
    code, stdout, _ = _cli(["fit-focal", str(tmp_path / "m.csv"), "--principal", "320", "240",
                            "-o", str(tmp_path / "curves.json"), "--json"], capsys)
    assert code == 0
    import json

    doc = json.loads((tmp_path / "curves.json").read_text())
    assert doc["a_y"] == pytest.approx(375.0, rel=1e-6)
    assert doc["b"] == pytest.approx(0.5387, rel=1e-5)

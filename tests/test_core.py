"""The shared core: ballistics (eq. 10), frames and camera files, file I/O, the CLI edge."""

from __future__ import annotations

import math

import click
import cv2
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hitme.ballistics import flight_position, flight_velocity, launch_velocity
from hitme.camera import CameraModel, RobotPose, cv_to_paper, paper_to_cv
from hitme.camerafile import load_camera, save_camera
from hitme.cli import run
from hitme.errors import BouncesFileError, InputError, OverwriteError
from hitme.fileio import (
    atomic_path,
    check_writable,
    read_table,
    write_csv_atomic,
    write_text_atomic,
)
from hitme.schemas import BOUNCES_COLUMNS
from hitme.tables import load_bounces, save_bounces

finite = st.floats(-5, 5, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(x0=st.tuples(finite, finite), x1=st.tuples(finite, finite), tau=st.floats(0.05, 3))
def test_flight_hits_both_bounces_and_obeys_gravity(x0, x1, tau):
    a = np.r_[x0, 0.0]
    b = np.r_[x1, 0.0]
    np.testing.assert_allclose(flight_position(a, b, tau, 0.0), a, atol=1e-12)
    np.testing.assert_allclose(flight_position(a, b, tau, tau), b, atol=1e-9)
    # Velocity is the time derivative of position (central difference is exact for a parabola).
    t, h = 0.3 * tau, 1e-4
    dv = (flight_position(a, b, tau, t + h) - flight_position(a, b, tau, t - h)) / (2 * h)
    np.testing.assert_allclose(dv, flight_velocity(a, b, tau, t), atol=1e-7)
    np.testing.assert_allclose(flight_velocity(a, b, tau, 0.0), launch_velocity(a, b, tau))
    # Symmetric flight: the vertical velocity at landing is minus the launch one.
    assert flight_velocity(a, b, tau, tau)[2] == pytest.approx(-launch_velocity(a, b, tau)[2])


def test_ballistics_broadcasts_and_checks_shape():
    x0 = np.zeros((4, 3))
    x1 = np.tile([1.0, 2.0, 0.0], (4, 1))
    v = flight_velocity(x0, x1, np.full(4, 0.5), np.linspace(0, 0.5, 4))
    assert v.shape == (4, 3)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        flight_velocity([0, 0], [1, 1], 1.0, 0.0)


@settings(max_examples=50, deadline=None)
@given(p=st.tuples(finite, finite, finite))
def test_cv_paper_round_trip(p):
    np.testing.assert_allclose(paper_to_cv(cv_to_paper(p)), p)
    x_cv, y_cv, z_cv = p
    np.testing.assert_allclose(cv_to_paper(p), [x_cv, z_cv, -y_cv])


@settings(max_examples=50, deadline=None)
@given(yaw=st.floats(-math.pi, math.pi), pitch=st.floats(-1, 1), roll=st.floats(-1, 1),
       p=st.tuples(finite, finite, finite))
def test_robot_pose_is_a_rigid_motion(yaw, pitch, roll, p):
    pose = RobotPose(np.array([0.5, -1.0, 0.1]), yaw, pitch, roll)
    R = pose.rotation_g_from_p()
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(pose.grid_to_paper(pose.paper_to_grid(p)), p, atol=1e-12)


def test_robot_pose_axes():
    pose = RobotPose(np.zeros(3), yaw_rad=math.pi / 2)  # looking along +y_G
    np.testing.assert_allclose(pose.paper_to_grid([0, 1, 0]), [0, 1, 0], atol=1e-12)  # forward
    np.testing.assert_allclose(pose.paper_to_grid([1, 0, 0]), [1, 0, 0], atol=1e-12)  # right
    np.testing.assert_allclose(pose.paper_to_grid([0, 0, 1]), [0, 0, 1], atol=1e-12)  # up
    up = RobotPose(np.zeros(3), yaw_rad=0.0, pitch_rad=0.3)
    assert up.paper_to_grid([0, 1, 0])[2] == pytest.approx(math.sin(0.3))


def _camera() -> CameraModel:
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    dist = np.array([-0.12, 0.03, 0.001, -0.0005, 0.0])
    # A camera 3 m above (2, 2), looking down, slightly tilted.
    R = cv2.Rodrigues(np.array([math.pi - 0.1, 0.05, 0.0]))[0]
    C = np.array([2.0, 2.2, 3.0])
    rvec = cv2.Rodrigues(R)[0].ravel()
    return CameraModel(K, dist, 1280, 720, rvec, -R @ C)


def test_camera_project_and_back_to_plane_round_trip():
    cam = _camera()
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(1, 3, 50), rng.uniform(1, 3, 50), rng.uniform(0, 0.5, 50)])
    px = cam.project(pts)
    back = cam.pixels_to_plane(px, pts[:, 2])
    np.testing.assert_allclose(back, pts, atol=1e-7)
    np.testing.assert_allclose(cam.centre_g(), [2.0, 2.2, 3.0], atol=1e-12)


def test_camera_file_round_trip(tmp_path):
    cam = _camera()
    path = tmp_path / "cam.yaml"
    save_camera(path, cam)
    back = load_camera(path)
    np.testing.assert_allclose(back.camera_matrix, cam.camera_matrix)
    np.testing.assert_allclose(back.distortion, cam.distortion)
    np.testing.assert_allclose(back.rvec, cam.rvec)
    np.testing.assert_allclose(back.tvec, cam.tvec)
    assert (back.width, back.height) == (1280, 720)
    assert "camera_matrix" in path.read_text()


@pytest.mark.parametrize("text, needle", [
    ("%YAML:1.0\n---\nimage_width: 10\n", "camera_matrix"),
    ("not yaml at all: [", "FileStorage"),
])
def test_camera_file_errors(tmp_path, text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=needle) as info:
        load_camera(path)
    assert str(path) in str(info.value)


def test_check_writable_and_atomic(tmp_path):
    p = tmp_path / "out.csv"
    write_text_atomic(p, "a\n")
    with pytest.raises(OverwriteError, match="--force"):
        check_writable(p)
    assert check_writable(p, force=True) == p
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("boom")
    assert p.read_text() == "a\n"
    assert [f.name for f in tmp_path.iterdir()] == ["out.csv"]


def test_read_table_errors(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t_s,x_m\n0,1\n0.1,\n")
    with pytest.raises(InputError, match=r"x_m has an empty or NaN value at data row 2"):
        read_table(p, ["t_s", "x_m"])
    assert len(read_table(p, ["t_s", "x_m"], allow_nan=True)) == 2
    with pytest.raises(InputError, match="missing column"):
        read_table(p, ["t_s", "y_m"])
    p.write_text("t_s,x_m\n0,abc\n")
    with pytest.raises(InputError, match="non-numeric value 'abc'"):
        read_table(p, ["t_s", "x_m"])
    with pytest.raises(InputError, match="no such file"):
        read_table(tmp_path / "none.csv", ["t_s"])
    p.write_text("")
    with pytest.raises(InputError, match="not a readable CSV"):
        read_table(p, ["t_s"])
    df = pd.DataFrame({"t_s": [0.0], "x_m": [1.0]})
    df.to_csv(p, index=False)
    assert read_table(p, ["t_s", "x_m"])["x_m"].dtype == float


def test_cli_edge_turns_library_errors_into_one_line(capsys):
    @click.command()
    def boom():
        raise InputError("has no rows", "run.csv")

    assert run(boom, "tool", []) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == "tool: error: run.csv: has no rows\n"


@settings(max_examples=60, deadline=None)
@given(
    floats=st.lists(st.floats(allow_infinity=False, width=64), min_size=1, max_size=6),
    text=st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=6),
)
def test_csv_from_columns_is_the_same_text_as_pandas(tmp_path_factory, floats, text):
    # The annotate command writes bounces.csv from plain columns (no pandas import); the file
    # must not depend on which path wrote it.
    n = len(floats)
    cols = {"throw": np.arange(n), "t_s": np.array(floats), "source": np.array([text] * n),
            "ok": np.arange(n) % 2 == 0,
            "note": np.array([None if i % 3 == 0 else float("nan") if i % 3 == 1 else text
                              for i in range(n)], dtype=object)}
    d = tmp_path_factory.mktemp("csv")
    write_csv_atomic(d / "a.csv", cols)
    write_csv_atomic(d / "b.csv", pd.DataFrame(cols))
    assert (d / "a.csv").read_bytes() == (d / "b.csv").read_bytes()


def test_csv_from_columns_refuses_ragged_columns(tmp_path):
    with pytest.raises(ValueError, match="different lengths"):
        write_csv_atomic(tmp_path / "a.csv", {"a": np.zeros(2), "b": np.zeros(3)})
    assert not (tmp_path / "a.csv").exists()


def test_console_script_exit_with_stdout_closed(tmp_path):
    # `grid design --json >&-`: Python starts with sys.stdout None; the exit must not crash.
    import os
    import subprocess
    import sys

    code = ("import click\nfrom hitme.cli import main_exit\n@click.command()\n"
            "def cli():\n    click.echo('x', err=True)\nmain_exit(cli, 'tool')\n")
    proc = subprocess.run([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True,
                          preexec_fn=lambda: os.close(1))
    assert proc.returncode == 0 and proc.stderr == "x\n"


def test_console_script_exit_flushes_output_and_keeps_the_code(tmp_path):
    # main_exit ends the process without the interpreter's teardown: the exit code and every
    # byte already printed must survive it (a pipe, so stdout is block-buffered).
    import subprocess
    import sys

    code = (
        "import click\n"
        "from hitme.cli import main_exit\n"
        "from hitme.errors import InputError\n"
        "@click.command()\n"
        "@click.argument('n', type=int)\n"
        "def cli(n):\n"
        "    click.echo('x' * n)\n"
        "    if n > 5000:\n"
        "        raise InputError('is too long', 'in.csv')\n"
        "main_exit(cli, 'tool')\n"
    )
    ok = subprocess.run([sys.executable, "-c", code, "3000"], capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout == "x" * 3000 + "\n" and ok.stderr == ""
    bad = subprocess.run([sys.executable, "-c", code, "9000"], capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stdout) == 9001
    assert bad.stderr == "tool: error: in.csv: is too long\n"


def test_folders_are_refused_as_files(tmp_path):
    with pytest.raises(InputError, match="is a folder"):
        check_writable(tmp_path, force=True)
    with pytest.raises(InputError, match="is a folder"):
        read_table(tmp_path, ["t_s"])


def test_figure_path_suffix_is_checked_before_any_work(tmp_path):
    from hitme.fileio import check_figure_path

    assert check_figure_path(tmp_path / "a.pdf").suffix == ".pdf"
    with pytest.raises(InputError, match="suffix '.txt'"):
        check_figure_path(tmp_path / "a.txt")


@pytest.mark.parametrize("bad", [
    dict(camera_matrix=np.array([[np.nan, 0, 1], [0, 1, 1], [0, 0, 1]])),
    dict(camera_matrix=np.array([[-5.0, 0, 1], [0, 5, 1], [0, 0, 1]])),
    dict(distortion=np.array([0, 0, 0, 0, np.inf])),
    dict(width=0),
])
def test_camera_model_rejects_nonsense(bad):
    base = dict(camera_matrix=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
                distortion=np.zeros(5), width=640, height=480)
    with pytest.raises(ValueError):
        CameraModel(**{**base, **bad})


def test_finite_option_type_names_the_option(capsys):
    from hitme.cli import FINITE

    @click.command()
    @click.option("--offset", type=FINITE)
    def cmd(offset):
        click.echo(offset)

    assert run(cmd, "tool", ["--offset", "nan"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "--offset" in err and len(err.strip().splitlines()) == 1


def test_camera_size_check_names_the_camera_file(tmp_path):
    path = tmp_path / "cam.yaml"
    save_camera(path, _camera())
    cam = load_camera(path)
    cam.check_image_size(1280, 720)
    with pytest.raises(InputError, match="1280x720 images but the video is 640x480") as info:
        cam.check_image_size(640, 480)
    assert str(path) in str(info.value)


# --- video: one Frame, one reader, one VideoError -------------------------------------------

def _clip(path, n=4, shape=(48, 64)):
    from hitme.video import write_video

    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 255, (*shape, 3), dtype=np.uint8) for _ in range(n)]
    write_video(path, frames, np.arange(n) / 30.0)
    return frames


def test_frames_in_either_pixel_format_are_the_same_frames(tmp_path):
    from hitme.video import PixelFormat, decode_only, read_frames

    _clip(tmp_path / "v.mp4")
    yuv = list(read_frames(tmp_path / "v.mp4", PixelFormat.YUV420P))
    bgr = list(read_frames(tmp_path / "v.mp4", PixelFormat.BGR24))
    assert [f.t_s for f in yuv] == [f.t_s for f in bgr] == pytest.approx(np.arange(4) / 30.0)
    assert [f.index for f in yuv] == [0, 1, 2, 3]
    f, g = yuv[1], bgr[1]
    assert f.y.shape == (48, 64) and f.cb.shape == f.cr.shape == (24, 32)
    assert g.image_bgr.shape == (48, 64, 3) and f.height == g.height == 48
    # The luma of the BGR picture is the decoded luma (limited-range BT.601), to rounding.
    luma = cv2.cvtColor(g.image_bgr, cv2.COLOR_BGR2YUV)[..., 0].astype(float)
    assert np.median(np.abs(16 + luma * 219 / 255 - f.y)) < 3
    with pytest.raises(ValueError, match="is yuv420p, not bgr24"):
        _ = f.image_bgr
    with pytest.raises(ValueError, match="is bgr24, not yuv420p"):
        _ = g.cb
    picked = [h.index for h in read_frames(tmp_path / "v.mp4", PixelFormat.BGR24, start=1,
                                           step=2)]
    assert picked == [1, 3]
    assert decode_only(tmp_path / "v.mp4") == decode_only(tmp_path / "v.mp4",
                                                           PixelFormat.BGR24) == 4


def test_frame_from_planes_checks_the_shapes():
    from hitme.video import Frame, PixelFormat

    y = np.arange(16, dtype=np.uint8).reshape(4, 4)
    f = Frame.from_planes(0, 0.0, y, np.full((2, 2), 7, np.uint8), np.full((2, 2), 9, np.uint8))
    assert f.pixel_format is PixelFormat.YUV420P
    np.testing.assert_array_equal(f.y, y)
    assert (f.cb == 7).all() and (f.cr == 9).all()
    with pytest.raises(ValueError, match=r"need planes \(H, W\)"):
        Frame.from_planes(0, 0.0, y, np.zeros((2, 3), np.uint8), np.zeros((2, 3), np.uint8))


def test_every_stage_raises_the_one_video_error(tmp_path):
    # Regression (issue 13): annotate and track had VideoError classes of their own that were
    # not hitme.errors.VideoError.
    from annotate.video import probe
    from annotate.video import read_frames as annotate_frames
    from hitme.errors import VideoError
    from track.video import read_frames as track_frames

    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"this is not a video")
    for read in (probe, lambda p: list(annotate_frames(p)), lambda p: list(track_frames(p))):
        with pytest.raises(VideoError, match="cannot open") as info:
            read(bad)
        assert type(info.value) is VideoError and isinstance(info.value, InputError)


def _bounces_file(tmp_path, **over):
    rows = {"throw": [1, 1], "bounce": [1, 2], "t_s": [0.0, 0.9], "x_m": [0.5, 2.0],
            "y_m": [0.5, 1.0], "sigma_t_s": 0.002, "sigma_x_m": 0.004, "sigma_y_m": 0.004,
            "frame": [0, 27], "confidence": 0.9, "source": ["auto", "manual"],
            "t_video_s": [0.001, 0.899]}
    rows.update(over)
    p = tmp_path / "bounces.csv"
    pd.DataFrame(rows).to_csv(p, index=False)
    return p


def test_bounces_round_trip_keeps_the_files_columns_and_rows(tmp_path):
    """What annotate's review and --merge need of hitme.tables.load_bounces: the table as the
    file has it (its extra columns, its order), checked once, written back unchanged."""
    p = _bounces_file(tmp_path)
    b = load_bounces(p, complete=True)
    assert list(b.table.columns) == [*BOUNCES_COLUMNS, "t_video_s"]
    assert b.table["source"].tolist() == ["auto", "manual"] and len(b) == 2
    save_bounces(tmp_path / "again.csv", b)
    back = load_bounces(tmp_path / "again.csv", complete=True)
    pd.testing.assert_frame_equal(back.table, b.table)


@pytest.mark.parametrize("over, match", [
    ({"source": ["auto", "robot"]}, "column source must be one of auto, manual"),
    ({"frame": [0, None]}, "column frame is empty or NaN"),
    ({"confidence": ["0.9", "high"]}, "column confidence has a non-numeric value"),
    ({"t_s": [0.0, None]}, "column t_s is empty or NaN"),
])
def test_a_complete_bounces_table_is_checked_like_annotate_did(tmp_path, over, match):
    with pytest.raises(BouncesFileError, match=match) as caught:
        load_bounces(_bounces_file(tmp_path, **over), complete=True)
    assert str(caught.value).startswith(str(tmp_path / "bounces.csv"))


def test_a_complete_bounces_table_needs_every_design_column(tmp_path):
    p = _bounces_file(tmp_path)
    pd.read_csv(p).drop(columns=["source"]).to_csv(p, index=False)
    assert len(load_bounces(p)) == 2  # what estimate needs is there
    with pytest.raises(BouncesFileError, match="missing column.*source"):
        load_bounces(p, complete=True)

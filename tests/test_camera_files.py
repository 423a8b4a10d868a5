"""Camera files: every variant read with its exact values or refused in one line by every tool.

Files are written by OpenCV itself (``cv2.FileStorage``, with the keys of OpenCV's
calibration samples) and by hand (ROS ``camera_info``, Kalibr camchains, damaged files);
refusals are checked through ``annotate bounces``, ``annotate review``, ``track run`` and
``report compare`` (docs/formats.md, "Camera file").
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from clitools import assert_refused, invoke, snapshot
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hitme.camera import CameraModel
from hitme.camerafile import MAX_CAMERA_DISTANCE_M, load_camera, read_camera_file, save_camera
from hitme.errors import InputError

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
pytestmark = pytest.mark.skipif(not (SAMPLE / "webcam.mp4").exists(), reason="no data/sample")

K = np.array([[600.5, 0.0, 319.25], [0.0, 601.25, 239.75], [0.0, 0.0, 1.0]])
D5 = np.array([-0.0812345678901234, 0.0234, 0.00012, -0.00034, -0.0056])
D8 = np.r_[D5, 0.011, -0.0022, 0.00033]
D14 = np.r_[D8, 0.0001, -0.0002, 0.0003, -0.0004, 0.001, -0.002]
D4 = np.array([0.05, -0.012, 0.0031, -0.0007])


def _fs_file(path: Path, entries: dict, suffix: str = ".yml", comments: tuple[str, ...] = ()):
    """Write ``entries`` with cv2.FileStorage (its format chosen by ``suffix``), then move
    the file to ``path``: the reader must tell the format from the content."""
    tmp = path.with_name(path.name + suffix)
    fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        fs.write(key, value)
    for c in comments:
        fs.writeComment(c)
    fs.release()
    os.replace(tmp, path)
    return path


def _calibration_sample(path: Path, dist: np.ndarray, suffix: str = ".yml", **extra) -> Path:
    """The keys OpenCV's samples/cpp/calibration.cpp writes (distortion as a column)."""
    entries = {
        "calibration_time": "Thu Dec 17 11:00:00 2026", "nr_of_frames": 25,
        "image_width": 640, "image_height": 480, "board_width": 9, "board_height": 6,
        "square_size": 0.025, "flags": cv2.CALIB_FIX_ASPECT_RATIO, **extra,
        "camera_matrix": K, "distortion_coefficients": dist.reshape(-1, 1),
        "avg_reprojection_error": 0.21,
        "per_view_reprojection_errors": np.full((25, 1), 0.2, np.float32),
        "extrinsic_parameters": np.zeros((25, 6)),
    }
    return _fs_file(path, entries, suffix, comments=("flags: +fix_aspectRatio",))


def _ros(path: Path, model: str, dist: np.ndarray, k=K, size=(640, 480)) -> Path:
    """A ROS camera_info YAML as camera_calibration_parsers writes it (by hand)."""
    def block(name, rows, cols, data):
        return (f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: ["
                + ", ".join(repr(float(v)) for v in np.ravel(data)) + "]\n")
    proj = np.column_stack([k, np.zeros(3)])
    path.write_text(f"image_width: {size[0]}\nimage_height: {size[1]}\ncamera_name: overhead\n"
                    + block("camera_matrix", 3, 3, k) + f"distortion_model: {model}\n"
                    + block("distortion_coefficients", 1, len(dist), dist)
                    + block("rectification_matrix", 3, 3, np.eye(3))
                    + block("projection_matrix", 3, 4, proj))
    return path


def _kalibr(path: Path, cams: int = 1, model: str = "radtan", camera_model: str = "pinhole",
            dist=D4) -> Path:
    text = ""
    intrinsics = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    for i in range(cams):
        text += (f"cam{i}:\n  cam_overlaps: []\n  camera_model: {camera_model}\n"
                 f"  distortion_coeffs: [{', '.join(map(repr, map(float, dist)))}]\n"
                 f"  distortion_model: {model}\n"
                 f"  intrinsics: [{', '.join(repr(float(v)) for v in intrinsics)}]\n"
                 f"  resolution: [640, 480]\n  rostopic: /cam{i}/image_raw\n")
    path.write_text(text)
    return path


def _exact(cam, dist, model="pinhole", size=(640, 480), readout=None, fmt=None):
    np.testing.assert_array_equal(cam.camera_matrix, K)
    np.testing.assert_array_equal(cam.distortion, dist)
    assert (cam.width, cam.height) == size
    assert cam.model == model
    if hasattr(cam, "format"):
        assert cam.readout_s == readout
        assert fmt is None or cam.format == fmt
    else:
        assert cam.rolling_shutter_readout_s == readout


# --- every variant, loaded with its exact values -------------------------------------------

@pytest.mark.parametrize("dist", [D5, D8, D14, D4[:4]], ids=["5", "8", "14", "4"])
@pytest.mark.parametrize("suffix", [".yml", ".xml", ".json"])
def test_opencv_calibration_sample_files_load_exactly(tmp_path, dist, suffix):
    path = _calibration_sample(tmp_path / "camera.cam", dist, suffix)
    _exact(read_camera_file(path), dist, fmt="opencv")
    _exact(load_camera(path), dist)


def test_opencv_tutorial_fisheye_flag_is_read_not_ignored(tmp_path):
    fish = _calibration_sample(tmp_path / "fish.yml", D4, fisheye_model=1)
    _exact(read_camera_file(fish), D4, model="fisheye")
    _exact(load_camera(fish), D4, model="fisheye")
    plain = _calibration_sample(tmp_path / "pin.yml", D5, fisheye_model=0)
    _exact(load_camera(plain), D5)


def test_hitme_files_round_trip_with_pose_readout_and_model(tmp_path):
    rvec, tvec = np.array([3.0466, 0.01, -0.02]), np.array([-1.5, 1.4932, 4.0768])
    path = tmp_path / "cam.yaml"
    save_camera(path, CameraModel(K, D8, 640, 480, rvec, tvec, rolling_shutter_readout_s=0.0275))
    assert "distortion_model: pinhole" in path.read_text()
    cam = load_camera(path)
    _exact(cam, D8, readout=0.0275)
    np.testing.assert_array_equal(cam.rvec, rvec)
    np.testing.assert_array_equal(cam.tvec, tvec)


def test_a_plain_pair_takes_the_video_size_with_a_warning_or_is_refused(tmp_path):
    path = _fs_file(tmp_path / "pair.yaml", {"camera_matrix": K,
                                              "distortion_coefficients": D5.reshape(1, -1)})
    f = read_camera_file(path)
    assert (f.width, f.height) == (None, None)
    with pytest.raises(InputError, match="no image size .* no video") as info:
        load_camera(path)
    assert str(path) in str(info.value)
    said: list[str] = []
    _exact(load_camera(path, SAMPLE / "webcam.mp4", said.append), D5)
    assert said == [f"{path}: states no image size (image_width, image_height); using the "
                    "video's 640x480"]


def test_a_plain_pair_for_another_image_size_is_refused(tmp_path):
    k = K.copy()
    k[:2, 2] = (959.5, 539.5)  # a 1920x1080 calibration
    path = _fs_file(tmp_path / "pair.yaml", {"camera_matrix": k, "distortion_coefficients": D5})
    with pytest.raises(InputError, match=r"principal point \(959.5, 539.5\) lies outside"):
        load_camera(path, SAMPLE / "webcam.mp4")


def test_annotate_passes_the_size_warning_on(tmp_path):
    from annotate.pipeline import AnnotateConfig, _Inputs

    path = _fs_file(tmp_path / "pair.yaml", {"camera_matrix": K, "distortion_coefficients": D5})
    inp = _Inputs.read(AnnotateConfig(video=SAMPLE / "overhead.mp4", grid=SAMPLE / "grid.json",
                                      camera=path))
    assert (inp.camera_in.width, inp.camera_in.height) == (640, 480)
    assert inp.camera_warnings == (f"{path}: states no image size (image_width, image_height); "
                                   "using the video's 640x480",)


@pytest.mark.parametrize("model, dist", [("plumb_bob", D5), ("rational_polynomial", D8)])
def test_ros_camera_info_loads_exactly(tmp_path, model, dist):
    path = _ros(tmp_path / "camera_info", model, dist)  # no suffix: told from the content
    _exact(read_camera_file(path), dist, fmt="ros")
    _exact(load_camera(path), dist)


def test_ros_equidistant_is_fisheye(tmp_path):
    path = _ros(tmp_path / "info.yaml", "equidistant", D4)
    _exact(read_camera_file(path), D4, model="fisheye", fmt="ros")
    _exact(load_camera(path), D4, model="fisheye")


def test_hitme_fisheye_file_round_trips_and_projects_as_fisheye(tmp_path):
    rvec, tvec = np.array([3.0466, 0.01, -0.02]), np.array([-1.5, 1.4932, 4.0768])
    path = tmp_path / "fish.yaml"
    fish = CameraModel(K, D4, 640, 480, rvec, tvec, model="fisheye")
    save_camera(path, fish)
    assert "distortion_model: fisheye" in path.read_text()
    back = load_camera(path)
    _exact(back, D4, model="fisheye")
    assert read_camera_file(path).format == "opencv"
    floor = np.array([[1.2, 1.9, 0.0], [0.4, 0.3, 0.0]])
    expect, _ = cv2.fisheye.projectPoints(floor.reshape(-1, 1, 3), rvec, tvec, K, D4)
    np.testing.assert_allclose(back.project(floor), expect.reshape(-1, 2), rtol=0, atol=1e-9)
    pinhole = CameraModel(K, D4, 640, 480, rvec, tvec)
    assert np.abs(pinhole.project(floor) - back.project(floor)).max() > 1.0


def test_kalibr_camchain_loads_cam0(tmp_path):
    path = _kalibr(tmp_path / "camchain.yaml")
    _exact(read_camera_file(path), D4, fmt="kalibr")
    _exact(load_camera(path), D4)
    none = _kalibr(tmp_path / "none.yaml", model="none")
    _exact(load_camera(none), np.zeros(5))
    fish = _kalibr(tmp_path / "fish.yaml", model="equidistant")
    assert read_camera_file(fish).model == "fisheye"
    _exact(load_camera(fish), D4, model="fisheye")


@pytest.mark.parametrize("make, needle", [
    (lambda p: _kalibr(p, cams=2), "2 cameras (cam0, cam1): which one is meant is ambiguous"),
    (lambda p: _kalibr(p, camera_model="omni"), "cam0.camera_model 'omni'"),
    (lambda p: _kalibr(p, model="fov", dist=[0.9]), "cam0.distortion_model 'fov'"),
    (lambda p: _ros(p, "plumb_bob", D8), "pinhole lens model takes 5 distortion coefficients"),
    (lambda p: _ros(p, "equidistant", D5), "fisheye lens model takes 4"),
    (lambda p: _ros(p, "thin_prism", D5), "unknown distortion_model 'thin_prism'"),
])
def test_bad_variants_are_one_line(tmp_path, make, needle):
    path = make(tmp_path / "c.yaml")
    with pytest.raises(InputError, match=re.escape(needle)) as info:
        read_camera_file(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


# --- damaged files: the one-line refusal of every tool ------------------------------------

def _edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    """The sample's webcam camera file with one edit."""
    text = (SAMPLE / "webcam_camera.yaml").read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def _tvec_in_mm(tmp_path: Path) -> Path:
    """The overhead camera (about 4 m above the grid) with its tvec in millimetres."""
    cam = load_camera(SAMPLE / "overhead_camera.yaml")
    text = (SAMPLE / "overhead_camera.yaml").read_text()
    old = "data: [" + text.split("tvec:")[1].split("data: [")[1].split("]")[0] + "]"
    assert np.allclose([float(v) for v in old[7:-1].split(",")], cam.tvec)
    path = tmp_path / "mm.yaml"
    path.write_text(text.replace(old, f"data: [ {', '.join(repr(float(v) * 1000) for v in cam.tvec)} ]"))
    return path


K_DATA = "data: [ 560., 0., 319.5, 0., 560.,"
BAD_FILES = {
    # issue 16 item 3: text in a matrix (cv2.error traceback on main)
    "text": (lambda d: _edited(d, "text.yaml", K_DATA, "data: [ abc, 0., 319.5, 0., 560.,"),
             "camera_matrix.data: element 0 is 'abc'"),
    # issue 16 item 7: an 8-bit matrix (OpenCV clamps 560 to 255 on main)
    "dt_u": (lambda d: _edited(d, "u8.yaml", "dt: d\n   data: [ 560.", "dt: u\n   data: [ 560."),
             "camera_matrix is stored as dt: u"),
    "dt_i": (lambda d: _edited(d, "i.yaml", "dt: d\n   data: [ 560.", "dt: i\n   data: [ 560."),
             "camera_matrix is stored as dt: i"),
    # issue 16 item 10: the pose in millimetres
    "tvec_mm": (_tvec_in_mm, "from the grid's origin (more than 100 m): is tvec in millimetres"),
    # issue 15: a fisheye file's coefficients must be the model's 4, never read as pinhole
    "fisheye5": (lambda d: _edited(d, "fish.yaml", "image_width:", "fisheye_model: 1\nimage_width:"),
                 "the fisheye lens model takes 4 distortion coefficients, got 5"),
    # issue 17: a multi-camera Kalibr chain
    "kalibr2": (lambda d: _kalibr(d / "chain.yaml", cams=2), "ambiguous"),
    # issue 14: a readout that is negative or NaN
    "readout_neg": (lambda d: _edited(d, "neg.yaml", "rolling_shutter_readout_s: 0.",
                                      "rolling_shutter_readout_s: -0.01"), "readout_s must be"),
    "readout_nan": (lambda d: _edited(d, "nan.yaml", "rolling_shutter_readout_s: 0.",
                                      "rolling_shutter_readout_s: .nan"), "readout_s must be"),
}


@pytest.fixture(scope="module")
def report_inputs(tmp_path_factory):
    from hitme.camera import RobotPose
    from reports.synthetic import make_flights, tracker_run, truth_at

    d = tmp_path_factory.mktemp("report_in")
    flights = make_flights(2, 2, seed=0)
    t0, t1 = flights.span_s
    truth_at(flights, np.arange(t0, t1, 1 / 100)).to_csv(d / "truth.csv", index=False)
    tracker_run(flights, RobotPose(np.array([0.0, 0.0, 0.1])), seed=1).to_csv(
        d / "run.csv", index=False)
    return d


def _commands(tool: str, cam: Path, out: Path, report_in: Path) -> tuple[str, list]:
    return {
        "annotate bounces": ("annotate", ["bounces", SAMPLE / "overhead.mp4", "--grid",
                                          SAMPLE / "grid.json", "--camera", cam, "-o",
                                          out / "b.csv"]),
        "annotate review": ("annotate", ["review", SAMPLE / "truth_bounces.csv", "--video",
                                         SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json",
                                         "--camera", cam, "--sheet", out / "s.pdf"]),
        "track run": ("track", ["run", SAMPLE / "webcam.mp4", "--camera", cam, "-o",
                                out / "run.csv"]),
        "report compare": ("report", ["compare", report_in / "run.csv", "--truth",
                                      report_in / "truth.csv", "--camera", cam, "-o",
                                      out / "r.pdf"]),
    }[tool]


TOOLS = ("annotate bounces", "annotate review", "track run", "report compare")


@pytest.mark.parametrize("tool", TOOLS)
@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_every_tool_refuses_a_bad_camera_file_in_one_line(tmp_path, capsys, report_inputs,
                                                          tool, case):
    make, needle = BAD_FILES[case]
    cam = make(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    prog, argv = _commands(tool, cam, out, report_inputs)
    before = snapshot(tmp_path)
    assert_refused(invoke(prog, argv, capsys), str(cam), needle, before=before,
                   folders=(tmp_path,))


def test_report_compare_refuses_a_camera_file_without_image_size(tmp_path, capsys,
                                                                 report_inputs):
    """report compare has no video to take the size from (the tools with one take it:
    test_a_plain_pair_takes_the_video_size_..., test_track_run_reads_...)."""
    cam = _fs_file(tmp_path / "pair.yaml", {"camera_matrix": K, "distortion_coefficients": D5})
    out = tmp_path / "out"
    out.mkdir()
    before = snapshot(tmp_path)
    prog, argv = _commands("report compare", cam, out, report_inputs)
    assert_refused(invoke(prog, argv, capsys), str(cam), "no image size", before=before,
                   folders=(tmp_path,))


def test_track_run_reads_ros_camera_info_and_a_plain_pair(tmp_path, capsys):
    """The same camera as the sample's file, as ROS camera_info and as a FileStorage pair
    without the image size: track run's output is identical to the original file's."""
    cam = load_camera(SAMPLE / "webcam_camera.yaml")
    ros = tmp_path / "webcam_info"
    _ros(ros, "plumb_bob", cam.distortion, k=cam.camera_matrix)
    pair = _fs_file(tmp_path / "pair.yaml", {"camera_matrix": cam.camera_matrix,
                                              "distortion_coefficients": cam.distortion})
    outputs = {}
    for name, path in (("orig", SAMPLE / "webcam_camera.yaml"), ("ros", ros), ("pair", pair)):
        res = invoke("track", ["run", SAMPLE / "webcam.mp4", "--camera", path, "--stop", "30",
                               "-o", tmp_path / f"{name}.csv"], capsys)
        assert res.code == 0, res.err
        outputs[name] = (tmp_path / f"{name}.csv").read_text()
        warned = [ln for ln in res.err.splitlines() if "no image size" in ln]
        assert warned == ([f"track: warning: {pair}: states no image size (image_width, "
                           "image_height); using the video's 640x480"] if name == "pair" else [])
    assert outputs["ros"] == outputs["orig"] == outputs["pair"]


def test_one_dimensional_arrays_written_from_python_are_read(tmp_path):
    path = _fs_file(tmp_path / "c.yaml", {"camera_matrix": K, "distortion_coefficients": D8,
                                           "image_width": 640, "image_height": 480})
    assert "opencv-nd-matrix" in path.read_text()
    _exact(load_camera(path), D8)
    bad = _fs_file(tmp_path / "k.yaml", {"camera_matrix": K.ravel(), "distortion_coefficients": D5,
                                          "image_width": 640, "image_height": 480})
    with pytest.raises(InputError, match=re.escape("camera_matrix must be 3 x 3, got shape (9,)")):
        load_camera(bad)


def test_the_distance_rule_is_100_m(tmp_path):
    assert MAX_CAMERA_DISTANCE_M == 100.0
    for z, ok in ((99.0, True), (101.0, False)):
        path = tmp_path / f"cam{z}.yaml"
        save_camera(path, CameraModel(K, D5, 640, 480, np.zeros(3), np.array([0.0, 0.0, z])))
        if ok:
            assert load_camera(path).tvec[2] == z
        else:
            with pytest.raises(InputError, match="101 m from the grid's origin"):
                load_camera(path)


@pytest.mark.parametrize("old, new, needle", [
    ("image_width: 640", "image_width: 640.5", "image_width must be a whole number"),
    ("image_width: 640", "image_width: wide", "image_width must be a whole number"),
    ("image_height: 480\n", "", "missing key image_height"),
    ("0., 0., 1. ]", "0., 0., 2. ]", "must be fx, s, cx; 0, fy, cy; 0, 0, 1"),
    ("rows: 3\n   cols: 3", "rows: 3\n   cols: 2", "camera_matrix.data must hold 6 numbers"),
    ("cols: 5", "cols: 4", "distortion_coefficients.data must hold 4 numbers"),
    ("560., 0., 319.5", "1e400, 0., 319.5", "finite"),
    ("dt: d\n   data: [ 560., 0., 319.5", "dt: f\n   data: [ 1e39, 0., 319.5",
     "camera_matrix holds values too large for its dt: f"),
    ("image_width:", "distortion_model: fisheye\nfisheye_model: 0\nimage_width:",
     "fisheye_model: 0 contradicts distortion_model"),
    ("tvec: !!opencv-matrix", "tvecs: !!opencv-matrix", "missing key tvec (a pose needs both)"),
])
def test_damaged_keys_are_named(tmp_path, old, new, needle):
    path = _edited(tmp_path, "cam.yaml", old, new)
    with pytest.raises(InputError, match=re.escape(needle)) as info:
        load_camera(path)
    assert str(info.value).startswith(f"{path}: ")


# --- save -> load round trip ----------------------------------------------------------------

@st.composite
def cameras(draw):
    w, h = draw(st.integers(16, 4096)), draw(st.integers(16, 4096))
    f = st.floats(20.0, 20000.0)
    k = np.array([[draw(f), draw(st.floats(-1.0, 1.0)), draw(st.floats(0, w))],
                  [0.0, draw(f), draw(st.floats(0, h))], [0.0, 0.0, 1.0]])
    model = draw(st.sampled_from(["pinhole", "fisheye"]))
    n = 4 if model == "fisheye" else draw(st.sampled_from([4, 5, 8, 12, 14]))
    dist = np.array(draw(st.lists(st.floats(-2.0, 2.0), min_size=n, max_size=n)))
    pose = draw(st.booleans())
    rvec = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)))
    tvec = np.array(draw(st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3)))
    readout = draw(st.one_of(st.none(), st.floats(0.0, 0.05)))
    return CameraModel(k, dist, w, h, rvec if pose else None, tvec if pose else None,
                       rolling_shutter_readout_s=readout, model=model)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cam=cameras())
def test_save_load_round_trip_is_exact(tmp_path, cam):
    path = tmp_path / "cam.yaml"
    save_camera(path, cam)
    back = load_camera(path)
    np.testing.assert_array_equal(back.camera_matrix, cam.camera_matrix)
    np.testing.assert_array_equal(back.distortion, cam.distortion)
    assert (back.width, back.height) == (cam.width, cam.height)
    assert back.rolling_shutter_readout_s == cam.rolling_shutter_readout_s
    assert back.model == cam.model
    for a, b in ((back.rvec, cam.rvec), (back.tvec, cam.tvec)):
        assert (a is None and b is None) or np.array_equal(a, b)
    path.unlink()

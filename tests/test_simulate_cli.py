"""``simulate experiment`` end to end on a tiny scene, its files, and its one-line errors."""

from __future__ import annotations

import dataclasses
import json

import av
import numpy as np
import pandas as pd
import pytest
from conftest import simulate_tiny

from hitme.camera import paper_to_cv
from hitme.camerafile import load_camera
from hitme.cli import run
from hitme.gridfile import load_grid
from hitme.schemas import BOUNCES_COLUMNS
from hitme.video import read_frame_times
from simulate.audio import onset_times
from simulate.cli import cli
from simulate.config import from_dict, load_config
from simulate.experiment import (
    FILES,
    TRAJECTORY_COLUMNS,
    load_scene,
    plan_scene,
    robot_pose_from_scene,
    truth_bounces,
    truth_trajectory,
)
from simulate.physics import simulate_motion
from simulate.presets import preset

TINY = """
[throws]
count = 1
bounces = 2
lead_in_s = 0.1
tail_s = 0.05

[overhead]
width = 320
height = 240
focal_px = 300.0
jitter_s = 0.002
drop_probability = 0.05
noise_sigma = 2.0

[webcam]
width = 320
height = 240
focal_px = 280.0
clock_offset_s = 0.125

[audio]
enabled = true
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return simulate_tiny(tmp_path_factory.mktemp("sim"), TINY, "--seed", "3")


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("simulate")
    return err[0]


def test_writes_every_file(tiny):
    out, _ = tiny
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)


def test_video_pts_are_the_frame_times(tiny):
    out, _ = tiny
    for name in ("overhead", "webcam"):
        frames = pd.read_csv(out / f"frames_{name}.csv")
        np.testing.assert_allclose(read_frame_times(out / f"{name}.mp4"), frames["t_s"], atol=1e-9)
        assert list(frames["frame"]) == list(range(len(frames)))
    webcam = pd.read_csv(out / "frames_webcam.csv")
    np.testing.assert_allclose(webcam["t_true_s"], webcam["t_s"] - 0.125, atol=1e-12)
    overhead = pd.read_csv(out / "frames_overhead.csv")
    assert (np.diff(overhead["nominal_index"]) >= 1).all()


def test_truth_files_follow_the_contracts(tiny):
    out, _ = tiny
    bounces = pd.read_csv(out / "truth_bounces.csv")
    assert list(bounces.columns[:len(BOUNCES_COLUMNS)]) == list(BOUNCES_COLUMNS)
    assert (bounces[["sigma_t_s", "sigma_x_m", "sigma_y_m"]] == 0).all().all()
    assert set(bounces["source"]) == {"auto"}
    assert list(bounces["bounce"]) == [1, 2]
    traj = pd.read_csv(out / "truth_trajectory.csv")
    assert list(traj.columns) == list(TRAJECTORY_COLUMNS)
    assert set(traj["camera"]) == {"overhead", "webcam"}
    assert not traj.isna().any().any()
    # The trajectory rows are at the frames' own times.
    frames = pd.read_csv(out / "frames_overhead.csv")
    rows = traj[traj["camera"] == "overhead"]
    np.testing.assert_allclose(frames["t_true_s"].to_numpy()[rows["frame"]], rows["t_s"],
                               atol=1e-9)
    # Each bounce's frame is the overhead frame nearest in time.
    for _, b in bounces.iterrows():
        assert b["frame"] == np.argmin(np.abs(frames["t_true_s"] - b["t_s"]))


def test_camera_files_grid_and_scene_agree(tiny):
    out, toml = tiny
    scene = load_scene(out)
    assert scene["seed"] == 3
    cfg = from_dict(scene["config"])
    assert cfg == dataclasses.replace(load_config(toml, preset("small")), seed=3)
    assert cfg.overhead.width == 320
    grid = load_grid(out / "grid.json")
    assert grid.size_m == cfg.grid.size_m
    webcam = load_camera(out / "webcam_camera.yaml")
    pose = robot_pose_from_scene(scene)
    pts = np.array([[1.0, 2.0, 0.5], [2.5, 0.3, 1.0]])
    np.testing.assert_allclose(webcam.grid_to_camera(pts), paper_to_cv(pose.grid_to_paper(pts)),
                               atol=1e-12)
    overhead = load_camera(out / "overhead_camera.yaml")
    assert (overhead.width, overhead.height) == (320, 240)
    np.testing.assert_allclose(overhead.centre_g(), scene["cameras"]["overhead"]["position_m"])


def test_same_seed_gives_the_same_truth_files(tiny):
    out, toml = tiny
    cfg = from_dict(load_scene(out)["config"])
    scene = plan_scene(cfg)
    bounces = truth_bounces(scene)
    written = pd.read_csv(out / "truth_bounces.csv")
    np.testing.assert_allclose(written["t_s"], bounces["t_s"], rtol=1e-11)
    np.testing.assert_allclose(written["x_m"], bounces["x_m"], rtol=1e-11)
    traj = truth_trajectory(scene)
    np.testing.assert_allclose(pd.read_csv(out / "truth_trajectory.csv")["z_m"], traj["z_m"],
                               rtol=1e-11)
    # Byte for byte, as written.
    for name, table in (("truth_bounces.csv", bounces), ("truth_trajectory.csv", traj)):
        assert table.to_csv(index=False, float_format="%.12g") == (out / name).read_text()
    other = truth_bounces(plan_scene(dataclasses.replace(cfg, seed=4)))
    assert not np.allclose(other["x_m"], bounces["x_m"])


def test_audio_onsets_are_where_the_bounces_are_heard(tiny):
    out, _ = tiny
    cfg = from_dict(load_scene(out)["config"])
    motion = simulate_motion(cfg)
    mic = load_camera(out / "overhead_camera.yaml").centre_g()
    expected = onset_times(motion.bounces(), mic, cfg.audio, 0.0)
    with av.open(str(out / "overhead.mp4")) as container:
        frames = list(container.decode(audio=0))
        rate = frames[0].sample_rate
        t0 = float(frames[0].pts * frames[0].time_base)
        x = np.concatenate([f.to_ndarray()[0] for f in frames])
    loud = np.abs(x) > 20 * cfg.audio.noise
    first = t0 + np.flatnonzero(loud)[0] / rate
    assert abs(first - expected[0]) < 2e-3


def test_refuses_to_overwrite(tiny, capsys):
    out, toml = tiny
    code = run(cli, "simulate", ["experiment", "-o", str(out), "--config", str(toml)])
    assert code == 2
    assert "refusing to overwrite" in _one_error_line(capsys)


@pytest.mark.parametrize("toml, message", [
    ("[ball]\ndiameter_m = -0.1\n", "ball.diameter_m must be > 0"),
    ("[overhead]\nlook_at_m = [1.5, 30.0, 4.0]\n", "cannot see|sees only"),
    ("[throws]\nmax_flight_s = 1.0\n[[throw]]\nrelease_m = [1.5, 1.5, 1.0]\n"
     "velocity_mps = [0.0, 0.0, 20.0]\n", "never lands"),
    ("[ball]\ndiameter = 0.1\n", "unknown key ball.diameter"),
    ("[ball\n", "not a valid TOML"),
])
def test_bad_configuration_exits_2_with_one_line_and_no_output(tmp_path, capsys, toml, message):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    out = tmp_path / "out"
    code = run(cli, "simulate", ["experiment", "-o", str(out), "--config", str(path)])
    assert code == 2
    line = _one_error_line(capsys)
    assert any(m in line for m in message.split("|")), line
    assert not out.exists() or not any(out.iterdir())


def test_help_has_an_example(capsys):
    assert run(cli, "simulate", ["experiment", "--help"]) == 0
    assert "simulate experiment -o" in capsys.readouterr().out


def test_scene_json_names_the_robot_pose(tiny):
    out, _ = tiny
    doc = json.loads((out / "scene.json").read_text())
    assert set(doc["robot_pose"]) == {"x_m", "y_m", "z_m", "yaw_rad", "pitch_rad", "roll_rad"}
    assert doc["robot_pose"]["yaw_rad"] == pytest.approx(np.pi / 4)


def test_config_file_values_and_preset_mismatch(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text('preset = "hd"\nseed = 9\n[ball]\ndiameter_m = 0.067\n'
                    '[[throw]]\nrelease_m = [2.0, 2.0, 1.0]\nvelocity_mps = [-1.0, -1.0, 0.0]\n')
    cfg = load_config(path, preset("hd"))
    assert (cfg.seed, cfg.ball.diameter_m, cfg.overhead.width) == (9, 0.067, 1920)
    assert cfg.explicit_throws[0].release_m == (2.0, 2.0, 1.0)
    from simulate.errors import ConfigError

    with pytest.raises(ConfigError, match="for preset 'hd'"):
        load_config(path, preset("small"))


def test_the_committed_sample_is_what_the_simulator_makes():
    from pathlib import Path

    sample = Path(__file__).resolve().parents[1] / "data" / "sample"
    if not (sample / "scene.json").is_file():
        pytest.skip("data/sample not generated")
    scene_doc = load_scene(sample)
    cfg = from_dict(scene_doc["config"])
    assert cfg == dataclasses.replace(preset("small"), seed=1)
    scene = plan_scene(cfg)
    assert truth_bounces(scene).to_csv(index=False, float_format="%.12g") == (
        sample / "truth_bounces.csv").read_text()
    frames = pd.read_csv(sample / "frames_overhead.csv")
    np.testing.assert_allclose(read_frame_times(sample / "overhead.mp4"), frames["t_s"], atol=1e-9)
    assert sum(p.stat().st_size for p in sample.iterdir()) < 3_000_000


@pytest.mark.slow
def test_small_preset_end_to_end(tmp_path, capsys):
    out = tmp_path / "small"
    assert run(cli, "simulate", ["experiment", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["bounces"] == 9 and summary["preset"] == "small"
    for name in ("overhead", "webcam"):
        frames = pd.read_csv(out / f"frames_{name}.csv")
        assert len(frames) == summary["frames"][name]
        np.testing.assert_allclose(read_frame_times(out / f"{name}.mp4"), frames["t_s"], atol=1e-9)


def test_a_value_out_of_range_names_the_config_file_regression(tmp_path, capsys):
    """Review finding: `overhead.fps must be > 0` did not say which file set it."""
    from hitme.cli import run as run_cli
    from simulate.cli import cli as simulate_cli

    bad = tmp_path / "scene.toml"
    bad.write_text("[overhead]\nfps = 0\n")
    out = tmp_path / "exp"
    code = run_cli(simulate_cli, "simulate", ["experiment", "-o", str(out), "--config", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and str(bad) in err and "overhead.fps" in err and not out.exists()

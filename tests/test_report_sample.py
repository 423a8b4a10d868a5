"""`report compare` on the simulator's committed experiment (data/sample/), when it exists.

The run is the simulator's exact webcam-frame truth moved into frame P with the scene's robot
pose, plus N(0, 3 cm) per axis; the truth is `estimate`'s flights from the exact bounces with
the ball centre at D/2 at contact. The report must give back the injected noise.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import estimate.truth as est
from hitme.camera import RobotPose
from hitme.cli import run as run_cli
from hitme.tables import load_bounces
from reports.cli import cli
from reports.compare import CompareConfig, compare

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
NEEDED = ("scene.json", "truth_bounces.csv", "truth_trajectory.csv")
NOISE_M = 0.03


@pytest.mark.skipif(not all((SAMPLE / f).is_file() for f in NEEDED),
                    reason="data/sample/ not made yet")
def test_report_on_the_simulated_sample(tmp_path, capsys):
    scene = json.loads((SAMPLE / "scene.json").read_text())
    rp = scene["robot_pose"]
    pose = RobotPose(np.array([rp["x_m"], rp["y_m"], rp["z_m"]]), rp["yaw_rad"],
                     rp["pitch_rad"], rp["roll_rad"])
    traj = pd.read_csv(SAMPLE / "truth_trajectory.csv")
    web = traj[traj["camera"] == "webcam"]
    rng = np.random.default_rng(0)
    p = pose.grid_to_paper(web[["x_m", "y_m", "z_m"]].to_numpy())
    p = p + rng.normal(0.0, NOISE_M, p.shape)
    t_cam = web["t_camera_s"].to_numpy() if "t_camera_s" in web else web["t_s"].to_numpy()
    pd.DataFrame({"t_s": t_cam, "x_m": p[:, 0], "y_m": p[:, 1], "z_m": p[:, 2]}).to_csv(
        tmp_path / "run.csv", index=False)

    bounces = load_bounces(SAMPLE / "truth_bounces.csv")
    config = est.TruthConfig.for_ball(scene["ball_diameter_m"], g=scene["gravity_mps2"])
    t0, t1 = bounces.rows["t_s"].min(), bounces.rows["t_s"].max()
    truth = est.sample_truth(bounces, np.arange(t0, t1, 1 / 200), config=config)
    truth.to_csv(tmp_path / "truth.csv", index=False, float_format="%.12g")

    angles = np.degrees([rp["yaw_rad"], rp["pitch_rad"], rp["roll_rad"]])
    pose_arg = ",".join(f"{v:.12g}" for v in (rp["x_m"], rp["y_m"], rp["z_m"], *angles))
    code = run_cli(cli, "report", [
        "compare", str(tmp_path / "run.csv"), "--truth", str(tmp_path / "truth.csv"),
        "--camera-pose", pose_arg, "--estimate-offset", "-o", str(tmp_path / "report.pdf"),
        "--json-out", str(tmp_path / "m.json"), "--bootstrap", "200"])
    err = capsys.readouterr().err
    assert code == 0, err
    m = json.loads((tmp_path / "m.json").read_text())["runs"]["run"]
    # E|N(0, s^2 I_3)| = s * 2 sqrt(2 / pi)
    assert m["position_error"] == pytest.approx(NOISE_M * 2 * np.sqrt(2 / np.pi), rel=0.15)
    t_cam_offset = float(np.median(web["t_s"].to_numpy() - t_cam))  # webcam clock -> truth
    assert abs(m["time_offset_s"] - t_cam_offset) < 4 * m["time_offset_se_s"] + 1e-3
    assert m["velocity_source"] == "backward Euler"
    assert (tmp_path / "report.pdf").read_bytes().startswith(b"%PDF")


@pytest.mark.skipif(not all((SAMPLE / f).is_file() for f in NEEDED),
                    reason="data/sample/ not made yet")
def test_bounces_with_the_ball_diameter_score_the_centre(tmp_path):

    scene = json.loads((SAMPLE / "scene.json").read_text())
    rp = scene["robot_pose"]
    pose = RobotPose(np.array([rp["x_m"], rp["y_m"], rp["z_m"]]), rp["yaw_rad"],
                     rp["pitch_rad"], rp["roll_rad"])
    web = pd.read_csv(SAMPLE / "truth_trajectory.csv").query("camera == 'webcam'")
    p = pose.grid_to_paper(web[["x_m", "y_m", "z_m"]].to_numpy())
    pd.DataFrame({"t_s": web["t_s"], "x_m": p[:, 0], "y_m": p[:, 1], "z_m": p[:, 2]}).to_csv(
        tmp_path / "exact.csv", index=False)
    common = dict(runs=(tmp_path / "exact.csv",), bounces=SAMPLE / "truth_bounces.csv",
                  camera_pose=pose, n_bootstrap=0)
    centre = compare(CompareConfig(ball_diameter_m=scene["ball_diameter_m"], **common)).runs[0]
    default = compare(CompareConfig(**common)).runs[0]  # the project's one diameter, 0.17 m
    # the simulator's exact centre against estimate's flights through the exact bounces
    assert centre.metrics["position_error"].value < 1e-3
    assert scene["ball_diameter_m"] == 0.17
    assert default.metrics["position_error"].value == centre.metrics["position_error"].value


@pytest.mark.skipif(not all((SAMPLE / f).is_file() for f in NEEDED),
                    reason="data/sample/ not made yet")
def test_the_camera_file_gives_the_scene_pose(tmp_path, capsys):
    """``--camera webcam_camera.yaml`` reads the pose from the contract file itself."""
    from hitme.camerafile import load_camera

    scene = json.loads((SAMPLE / "scene.json").read_text())
    rp = scene["robot_pose"]
    pose = load_camera(SAMPLE / "webcam_camera.yaml").robot_pose()
    np.testing.assert_allclose(pose.position_m, [rp["x_m"], rp["y_m"], rp["z_m"]], atol=1e-9)
    np.testing.assert_allclose(pose.angles_rad(), [rp["yaw_rad"], rp["pitch_rad"], rp["roll_rad"]],
                               atol=1e-9)
    web = pd.read_csv(SAMPLE / "truth_trajectory.csv").query("camera == 'webcam'")
    p = pose.grid_to_paper(web[["x_m", "y_m", "z_m"]].to_numpy())
    pd.DataFrame({"t_s": web["t_s"], "x_m": p[:, 0], "y_m": p[:, 1], "z_m": p[:, 2]}).to_csv(
        tmp_path / "exact.csv", index=False)
    code = run_cli(cli, "report", [
        "compare", str(tmp_path / "exact.csv"), "--bounces", str(SAMPLE / "truth_bounces.csv"),
        "--ball-diameter", str(scene["ball_diameter_m"]),
        "--camera", str(SAMPLE / "webcam_camera.yaml"), "-o", str(tmp_path / "r.pdf"),
        "--json-out", str(tmp_path / "m.json"), "--bootstrap", "0"])
    assert code == 0, capsys.readouterr().err
    m = json.loads((tmp_path / "m.json").read_text())["runs"]["exact"]
    assert m["position_error"] < 1e-3
    code = run_cli(cli, "report", [
        "compare", str(tmp_path / "exact.csv"), "--bounces", str(SAMPLE / "truth_bounces.csv"),
        "--camera", str(SAMPLE / "webcam_camera.yaml"), "--camera-pose", "0,0,0,45",
        "-o", str(tmp_path / "r2.pdf")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and not (tmp_path / "r2.pdf").exists()

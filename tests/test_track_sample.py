"""The tracker on the committed simulator sample (data/sample/): measured against its truth.

The histogram shipped in track/data/ was trained on a different simulated experiment (seed 2),
so this is a held-out check of the default configuration and of the gravity-aware option.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hitme.camera import cv_to_paper
from hitme.camerafile import load_camera
from track.cli import DEFAULT_HISTOGRAM
from track.histogram import load_histogram
from track.pipeline import FilterKind, TrackerConfig, track_video

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"


@pytest.fixture(scope="module")
def sample():
    if not (SAMPLE / "webcam.mp4").is_file():
        pytest.skip("data/sample/ has no webcam footage")
    camera = load_camera(SAMPLE / "webcam_camera.yaml")
    scene = json.loads((SAMPLE / "scene.json").read_text())
    truth = pd.read_csv(SAMPLE / "truth_trajectory.csv")
    truth = truth[truth["camera"] == "webcam"].sort_values("t_camera_s")
    R, t = camera.rotation(), camera.tvec
    p = cv_to_paper(truth[["x_m", "y_m", "z_m"]].to_numpy() @ R.T + t)
    v = cv_to_paper(truth[["vx_mps", "vy_mps", "vz_mps"]].to_numpy() @ R.T)
    by_time = {round(tc, 6): i for i, tc in enumerate(truth["t_camera_s"].to_numpy())}
    return camera, float(scene["ball_diameter_m"]), by_time, p, v


def _errors(run: pd.DataFrame, by_time, p, v):
    rows = [by_time.get(round(t, 6)) for t in run["t_s"]]
    keep = np.array([r is not None for r in rows])
    idx = np.array([r for r in rows if r is not None])
    ep = np.linalg.norm(run[["x_m", "y_m", "z_m"]].to_numpy()[keep] - p[idx], axis=1)
    ev = np.linalg.norm(run[["vx_mps", "vy_mps", "vz_mps"]].to_numpy()[keep] - v[idx], axis=1)
    return ep, ev


def test_sample_position_and_the_gravity_velocity(sample):
    camera, diameter, by_time, p, v = sample
    hist = load_histogram(DEFAULT_HISTOGRAM)
    paper = track_video(SAMPLE / "webcam.mp4", hist, TrackerConfig(ball_diameter_m=diameter), camera)
    grav = track_video(SAMPLE / "webcam.mp4", hist,
                       TrackerConfig(ball_diameter_m=diameter, filter=FilterKind.GRAVITY), camera)
    assert paper.summary["frames_with_ball"] > 0.8 * len(p)
    ep_paper, ev_paper = _errors(paper.run, by_time, p, v)
    ep_grav, ev_grav = _errors(grav.run, by_time, p, v)
    assert len(ep_paper) > 0.8 * len(paper.run)          # every row is at a truth frame time
    assert np.median(ep_paper) < 0.3
    assert np.median(ep_grav) < np.median(ep_paper)
    assert ev_grav.mean() * 3 < ev_paper.mean()


def test_a_camera_file_for_another_image_size_is_refused(tmp_path, capsys):
    """Review finding: a 1920-wide camera file on 640x480 footage was used silently."""
    from dataclasses import replace

    from hitme.camerafile import save_camera
    from hitme.cli import run
    from track.cli import cli

    cam = replace(load_camera(SAMPLE / "webcam_camera.yaml"), width=1920, height=1080)
    bad = tmp_path / "cam.yaml"
    save_camera(bad, cam)
    out = tmp_path / "run.csv"
    code = run(cli, "track", ["run", str(SAMPLE / "webcam.mp4"), "--camera", str(bad), "-o", str(out)])
    _, err = capsys.readouterr()
    assert code == 2 and not out.exists()
    assert len(err.strip().splitlines()) == 1 and "1920x1080" in err and "640x480" in err
    assert str(bad) in err

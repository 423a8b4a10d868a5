"""A grid laid by hand (issue 15): simulate lays it, annotate notices it."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from clitools import assert_refused, invoke, snapshot
from conftest import simulate_tiny

from hitme import tags
from hitme.camerafile import load_camera
from hitme.gridfile import load_grid
from simulate.config import LayingConfig
from simulate.experiment import build_grid
from simulate.laying import lay_grid
from simulate.presets import HAND_LAID, preset

TINY_LAID = """
[throws]
count = 1
bounces = 2
lead_in_s = 0.1
tail_s = 0.05

[laying]
shift_sigma_m = 0.002

[overhead]
width = 320
height = 240
focal_px = 300.0
noise_sigma = 2.0

[webcam]
width = 160
height = 120
focal_px = 140.0
"""


@pytest.fixture(scope="module")
def laid_experiment(tmp_path_factory):
    """A tiny experiment whose 0.914 m roll strips were each laid 2 mm (sigma) off."""
    out, _ = simulate_tiny(tmp_path_factory.mktemp("laid"), TINY_LAID, "--seed", "3")
    return out


def test_lay_grid_moves_each_strip_rigidly_turns_and_stretches_it():
    nominal = build_grid(preset("small"))
    laid = lay_grid(nominal, HAND_LAID, np.random.default_rng(7))
    assert [s.label for s in laid.strips] == ["R1C1", "R1C2", "R1C3", "R1C4"]
    assert sorted(i for s in laid.strips for i in s.tag_ids) == list(range(48))
    for strip in laid.strips:
        assert 0.001 <= strip.stretch <= 0.003 and abs(strip.shift_m[0]) < 0.01
        for i in strip.tag_ids:
            np.testing.assert_allclose(laid.laid.tag(i).corners_m,
                                       strip.apply(nominal.tag(i).corners_m), atol=1e-15)
            moved = laid.laid.tag(i).centre_m - nominal.tag(i).centre_m
            np.testing.assert_allclose(laid.laid.tag(i).extra["displacement_m"], moved)
    d = np.array([t.extra["displacement_m"] for t in laid.laid.tags])
    assert 0.0005 < np.sqrt((d**2).sum(axis=1).mean()) < 0.01
    # the same seed, the same laying; a perfect laying moves nothing
    again = lay_grid(nominal, HAND_LAID, np.random.default_rng(7))
    np.testing.assert_array_equal(again.laid.tag_corners_m()[1], laid.laid.tag_corners_m()[1])
    still = lay_grid(nominal, LayingConfig(), np.random.default_rng(7))
    np.testing.assert_allclose(still.laid.tag_corners_m()[1], nominal.tag_corners_m()[1],
                               atol=1e-15)


def test_the_footage_shows_the_laid_grid_and_grid_json_stays_nominal(laid_experiment):
    out = laid_experiment
    scene = json.loads((out / "scene.json").read_text())
    assert scene["grid_laid_file"] == "grid_laid.json" and "grid_laid.json" in scene["files"]
    assert scene["config"]["laying"]["shift_sigma_m"] == 0.002
    assert len(scene["grid_laying"]["strips"]) == 4
    nominal = load_grid(out / "grid.json")
    np.testing.assert_array_equal(nominal.tag_corners_m()[1],
                                  build_grid(preset("small")).tag_corners_m()[1])
    laid = load_grid(out / "grid_laid.json")
    assert laid.extra["laying"]["paper"] == "roll:0.914"
    cam = load_camera(out / "overhead_camera.yaml")
    ok, frame = cv2.VideoCapture(str(out / "overhead.mp4")).read()
    assert ok
    found = tags.detect_tags(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY),
                             expected_ids=nominal.tag_corners_m()[0])
    assert len(found) >= 6
    errs = {}
    for name, spec in (("nominal", nominal), ("laid", laid)):
        corners = np.array([spec.tag(int(i)).corners_m for i in found.ids]).reshape(-1, 2)
        px = cam.project(np.c_[corners, np.zeros(len(corners))])
        errs[name] = float(np.median(np.linalg.norm(px - found.corners_px.reshape(-1, 2),
                                                    axis=1)))
    # measured: 0.03 px against the laid corners, 0.17 px against the nominal ones
    assert errs["laid"] < 0.06 < 0.12 < errs["nominal"]


def test_a_laying_in_centimetres_is_refused_in_one_line(tmp_path, capsys):
    toml = tmp_path / "scene.toml"
    toml.write_text("[laying]\nshift_sigma_m = 2.0\n")
    before = snapshot(tmp_path)
    result = invoke("simulate", ["experiment", "-o", tmp_path / "exp", "--config", toml], capsys)
    assert_refused(result, str(toml), "laying.shift_sigma_m", before=before, folders=(tmp_path,))


def test_annotate_warns_about_a_badly_laid_grid(laid_experiment, tmp_path, capsys):
    out = laid_experiment
    result = invoke("annotate", ["bounces", out / "overhead.mp4", "--grid", out / "grid.json",
                                 "--camera", out / "overhead_camera.yaml",
                                 "-o", tmp_path / "b.csv", "--json"], capsys)
    assert result.code == 0, result.err
    summary = json.loads(result.out)
    test = summary["rectification"]["tag_residual_test"]
    assert test["laid_badly"] and test["p_value"] < 1e-10 and test["dof"] >= 12
    worst = test["worst"][0]
    assert worst["mm"] > 2.0
    laying = [w for w in summary["warnings"] if "grid survey" in w]
    assert len(laying) == 1
    assert f"worst tags: {worst['id']} ({worst['mm']:.1f} mm" in laying[0]
    assert "do not lie where grid.json says" in result.err


def test_the_tiny_footage_with_the_grid_as_laid_does_not_warn(laid_experiment, tmp_path,
                                                               capsys):
    # grid_laid.json is exactly where the tags lie: a perfectly laid grid for the pipeline.
    # 320x240, tags 14 px wide: the decimated detector's quads of the edge tags are a pixel
    # off, and the line refinement used to give up on them (more than half a bit to move),
    # so they stayed millimetres off and the test warned (chi2 114 for 14 degrees of freedom)
    out = laid_experiment
    result = invoke("annotate", ["bounces", out / "overhead.mp4", "--grid",
                                 out / "grid_laid.json", "--camera", out / "overhead_camera.yaml",
                                 "-o", tmp_path / "b.csv", "--json"], capsys)
    assert result.code == 0, result.err
    summary = json.loads(result.out)
    test = summary["rectification"]["tag_residual_test"]
    # measured: chi2 1 for 16 degrees of freedom, the worst tag 0.24 mm off
    assert not test["laid_badly"] and test["p_value"] > 0.01 and test["dof"] >= 10
    assert test["worst"][0]["mm"] < 1.0
    assert not any("grid survey" in w for w in summary["warnings"])


def test_small_tags_corners_match_the_laid_grid_on_the_tiny_footage(laid_experiment):
    # The annotate pipeline's detector settings (quad_decimate 2) on the first frame: every
    # tag's corners within 0.2 px of the exact projection of where it lies (two used to keep
    # the detector's corners, 1.1 and 1.3 px off)
    out = laid_experiment
    laid, cam = load_grid(out / "grid_laid.json"), load_camera(out / "overhead_camera.yaml")
    ok, frame = cv2.VideoCapture(str(out / "overhead.mp4")).read()
    assert ok
    found = tags.detect_tags(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY),
                             expected_ids=laid.tag_corners_m()[0], quad_decimate=2.0)
    assert len(found) >= 6
    truth = np.array([cam.project(np.c_[laid.tag(int(i)).corners_m, np.zeros(4)])
                      for i in found.ids])
    err = np.linalg.norm(found.corners_px - truth, axis=2)
    assert err.max() < 0.2 and np.median(err) < 0.08


def test_the_perfect_sample_does_not_warn(annotated_sample, annotated_sample_self):
    for run in (annotated_sample, annotated_sample_self):
        test = run.summary["rectification"]["tag_residual_test"]
        # measured: chi2 49 for 96 degrees of freedom with the camera file, 36 without
        assert not test["laid_badly"] and test["p_value"] > 0.1
        assert test["worst"][0]["mm"] < 0.5
        assert not any("grid survey" in w for w in run.summary["warnings"])


@pytest.mark.slow
def test_grid_survey_of_the_laid_footage_finds_where_the_tags_lie(laid_experiment, tmp_path,
                                                                   capsys):
    out = laid_experiment
    laid_json = tmp_path / "grid_laid.json"
    result = invoke("grid", ["survey", out / "overhead.mp4", "--grid", out / "grid.json",
                             "--camera", out / "overhead_camera.yaml", "-o", laid_json,
                             "--threshold-mm", "1.5"], capsys)
    assert result.code == 0, result.err
    assert "tag(s) off by more than 1.5 mm" in result.out
    surveyed, truth, nominal = (load_grid(p) for p in (laid_json, out / "grid_laid.json",
                                                       out / "grid.json"))
    seen = [t.id for t in surveyed.tags if t.extra["surveyed"]]
    assert len(seen) >= 6

    def centres(spec):
        return np.array([spec.tag(i).centre_m for i in seen])

    def after_gauge(est, true):  # the similarity that best puts est on true, applied
        a, b = est - est.mean(axis=0), true - true.mean(axis=0)
        z = complex(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]),
                    np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])) / np.sum(a**2)
        moved = (a[:, 0] + 1j * a[:, 1]) * z
        return np.c_[moved.real, moved.imag] + true.mean(axis=0)

    def rms_mm(spec):
        e = after_gauge(centres(spec), centres(truth)) - centres(truth)
        return 1e3 * np.sqrt(np.mean(np.sum(e**2, axis=1)))

    # measured: 0.28 mm RMS surveyed (0.90 mm before the tags were held to their strips,
    # grid/survey_sheets.py), 2.10 mm for the nominal grid.json (320x240 at 10 mm/px, the far
    # tags 15 px wide; 0.14 against 2.16 mm on the small preset's 640x480)
    assert rms_mm(surveyed) < 0.5 < 1.8 < rms_mm(nominal)

"""The stages chained on the committed sample (data/sample/, the simulator's exact truth).

Each stage has its own tests; these check what only the chain shows: annotate's bounces
against the simulator's exact ones, and the truth that estimate builds from *annotated*
bounces staying within its own error bars at the promised rate.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from estimate.truth import TruthConfig, sample_truth
from hitme.tables import load_bounces

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"


@pytest.fixture(scope="module", params=["camera", "self-calibrated"])
def annotated(request) -> tuple[str, pd.DataFrame]:
    run = "annotated_sample" if request.param == "camera" else "annotated_sample_self"
    return request.param, load_bounces(request.getfixturevalue(run).bounces).rows


def _matched(bounces: pd.DataFrame) -> pd.DataFrame:
    truth = pd.read_csv(SAMPLE / "truth_bounces.csv")
    m = bounces.merge(truth, on=["throw", "bounce"], suffixes=("", "_true"))
    assert len(m) == len(truth) == len(bounces), "missed or spurious bounces"
    return m


def test_annotated_bounces_match_the_exact_ones(annotated):
    mode, bounces = annotated
    m = _matched(bounces)
    floor = np.hypot(m.x_m - m.x_m_true, m.y_m - m.y_m_true)
    floor_rms, time_rms = np.sqrt(np.mean(floor**2)), np.sqrt(np.mean((m.t_s - m.t_s_true) ** 2))
    # 640x480 at 30 fps (the small preset; the 5 mm / 5 ms targets are for 1920x1080, measured
    # by benchmarks/bench_annotate.py): measured 3.4 mm / 1.7 ms with the camera file,
    # 5.3 mm / 1.2 ms self-calibrated.
    assert floor_rms < (0.005 if mode == "camera" else 0.008), floor_rms
    assert time_rms < 0.004, time_rms
    assert set(m.source) == {"auto"}


def test_annotated_sigmas_are_honest(annotated):
    _, bounces = annotated
    m = _matched(bounces)
    z = np.concatenate([(m.x_m - m.x_m_true) / m.sigma_x_m, (m.y_m - m.y_m_true) / m.sigma_y_m,
                        (m.t_s - m.t_s_true) / m.sigma_t_s])
    assert np.mean(np.abs(z) < 2) >= 0.85
    assert np.mean(np.abs(z) < 0.1) < 0.5  # not inflated into meaninglessness


def test_truth_from_annotated_bounces_stays_within_its_sigma(annotated):
    _, bounces = annotated
    scene = json.loads((SAMPLE / "scene.json").read_text())
    assert scene["drag"] is False  # the sample is drag-free, so eq. 10 is the exact model
    traj = pd.read_csv(SAMPLE / "truth_trajectory.csv")
    rows = traj[traj["camera"] == "overhead"].reset_index(drop=True)
    truth = sample_truth(bounces, rows["t_s"].to_numpy(),
                         config=TruthConfig.for_ball(scene["ball_diameter_m"]))
    ref = rows.loc[truth["sample"]]
    assert len(truth) > 100
    z = np.concatenate([(truth[c].to_numpy() - ref[c].to_numpy()) / truth[f"sigma_{c}"].to_numpy()
                        for c in ("x_m", "y_m", "z_m")])
    share = float(np.mean(np.abs(z) < 2))
    assert 0.85 <= share <= 1.0, f"{share:.1%} of position errors within 2σ"
    err = np.linalg.norm(truth[["x_m", "y_m", "z_m"]].to_numpy() - ref[["x_m", "y_m", "z_m"]]
                         .to_numpy(), axis=1)
    assert float(np.sqrt(np.mean(err**2))) < 0.02  # centimetre truth from mm bounces
    assert math.isfinite(float(truth["delta_v_bound_mps"].mean()))


def test_without_a_camera_file_every_keyframes_tags_are_pooled(annotated_sample,
                                                                annotated_sample_self):
    """The sample's keyframes (one every 2 s) are all pooled without --camera: the corners
    of the pooled calibration are less noisy than one keyframe's (measured inside the tags);
    with a camera file only the first keyframe's tags are read."""
    rect = annotated_sample_self.summary["rectification"]
    key = rect["keyframes"]
    assert key["pooled"] >= 3 and key["not_pooled"] == []
    assert key["pooled_t_s"][0] == 0.0
    assert np.all(np.diff(key["pooled_t_s"]) == pytest.approx(2.0, abs=0.1))
    assert 0 < key["pooled_random_noise_px"] < key["keyframe_noise_px"]
    assert key["tags_added"] == []  # the first keyframe saw every tag
    assert annotated_sample.summary["rectification"]["keyframes"] is None
    # The tag residual test's corner noise (measured inside the tags, on the corners the
    # camera was calibrated from) against the first keyframe's alone: 0.023 against 0.033 px.
    from annotate.rectification import rectify_tags
    from annotate.video import read_frames
    from hitme.gridfile import load_grid
    from hitme.tags import detect_tags

    spec = load_grid(SAMPLE / "grid.json")
    first = next(iter(read_frames(SAMPLE / "overhead.mp4")))
    tags = detect_tags(first.y, spec.family, quad_decimate=2.0)
    _, one = rectify_tags(tags, spec, None, first.y.shape[1], first.y.shape[0], "sample")
    pooled_sigma = rect["tag_residual_test"]["sigma_px"]
    assert pooled_sigma < 0.8 * one.tag_test["sigma_px"]
    assert rect["rms_px"] < 0.8 * one.rms_px


def test_the_pooled_camera_is_solved_beside_the_decoding_once_the_last_keyframe_is_in(
        monkeypatch):
    """With as many keyframes as are pooled at most, the pooled calibration is queued in the
    worker at the last one (beside the rest of the frame pass), and gives the camera the
    pass's end gives."""
    from annotate import pipeline

    if not (SAMPLE / "overhead.mp4").exists():
        pytest.skip("no data/sample")
    inp = pipeline._Inputs.read(pipeline.AnnotateConfig(
        video=SAMPLE / "overhead.mp4", grid=SAMPLE / "grid.json", audio="off"))
    monkeypatch.setattr(pipeline, "MAX_KEYFRAMES", 3)
    early = pipeline._decode_pass(inp)
    assert early.pooled_job is not None and len(early.corner_jobs) == 2
    _, rect_early, _ = pipeline._camera(early, inp, [])
    monkeypatch.setattr(pipeline, "MAX_KEYFRAMES", 4)
    late = pipeline._decode_pass(inp)
    assert late.pooled_job is None and len(late.corner_jobs) == 2
    _, rect_late, _ = pipeline._camera(late, inp, [])
    assert rect_early.keyframes == rect_late.keyframes
    assert rect_early.keyframes["pooled"] == 3
    np.testing.assert_allclose(rect_early.camera.camera_matrix, rect_late.camera.camera_matrix)


def test_the_summary_says_which_chroma_siting_the_ball_was_read_with(annotated_sample):
    assert annotated_sample.summary["video"]["chroma_siting"] == "center"

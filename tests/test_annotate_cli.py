"""``annotate bounces`` end to end on the committed sample, and every bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from annotate.cli import cli
from annotate.video import read_frames
from hitme.cli import run
from hitme.schemas import BOUNCES_COLUMNS
from hitme.video import write_video

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
pytestmark = pytest.mark.skipif(not (SAMPLE / "overhead.mp4").exists(), reason="no data/sample")


def annotate(*args) -> int:
    return run(cli, "annotate", ["bounces", *map(str, args)])


def _errors(bounces: pd.DataFrame, truth: pd.DataFrame):
    e = []
    for _, r in bounces.iterrows():
        j = int(np.argmin(np.abs(truth.t_s - r.t_s)))
        e.append([r.t_s - truth.t_s[j], r.x_m - truth.x_m[j], r.y_m - truth.y_m[j]])
    return np.array(e)


@pytest.fixture
def annotated(annotated_sample, tmp_path):
    """A copy of the session's annotation of the sample (with its camera file)."""
    out = tmp_path / "bounces.csv"
    shutil.copy(annotated_sample.bounces, out)
    return out


def test_sample_bounces_match_the_truth(annotated):
    b = pd.read_csv(annotated)
    assert list(b.columns[: len(BOUNCES_COLUMNS)]) == list(BOUNCES_COLUMNS)
    truth = pd.read_csv(SAMPLE / "truth_bounces.csv")
    assert len(b) == len(truth)
    e = _errors(b, truth)
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < 0.006
    assert np.sqrt(np.mean(e[:, 1] ** 2 + e[:, 2] ** 2)) < 0.008
    assert (b.source == "auto").all() and (b.sigma_x_m > 0).all()
    assert b.groupby("throw").bounce.apply(lambda s: list(s) == list(range(1, len(s) + 1))).all()


def test_existing_output_is_never_overwritten(annotated, capsys):
    before = annotated.read_bytes()
    assert annotate(SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json", "-o", annotated) == 2
    assert "exists" in capsys.readouterr().err
    assert annotated.read_bytes() == before


def test_merge_keeps_manual_rows(annotated, tmp_path):
    b = pd.read_csv(annotated)
    edited = b.copy()
    edited.loc[0, ["x_m", "source"]] = [b.x_m[0] + 0.05, "manual"]  # a person fixed bounce 1
    edited = edited.drop(index=len(edited) - 1)  # and deleted an automatic one
    out = tmp_path / "bounces.csv"
    edited.to_csv(out, index=False)
    rc = annotate(SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json", "--camera",
                  SAMPLE / "overhead_camera.yaml", "-o", out, "--merge")
    assert rc == 0
    merged = pd.read_csv(out)
    manual = merged[merged.source == "manual"]
    assert len(manual) == 1 and manual.x_m.iloc[0] == pytest.approx(b.x_m[0] + 0.05)
    assert len(merged) == len(b)  # the deleted automatic row is re-detected, bounce 1 not doubled


def test_json_summary_and_debug(annotated_sample_self):
    out, dbg = annotated_sample_self.bounces, annotated_sample_self.debug
    s = annotated_sample_self.summary
    assert s["rectification"]["method"] in {"calibrated", "gravity"}
    assert s["rectification"]["leave_one_tag_out_rms_px"] < 0.5
    assert s["drift"]["max_px"] < 0.5
    assert set(s["timing"]) >= {"variable_frame_rate", "dropped", "duplicated"}
    b = pd.read_csv(out)
    assert len(s["bounces"]) == len(b)
    # The sample's camera looks nearly straight down: the tags cannot fix its focal length,
    # the flights (gravity) do; the floor points stay within a centimetre.
    e = _errors(b, pd.read_csv(SAMPLE / "truth_bounces.csv"))
    assert np.sqrt(np.mean(e[:, 1] ** 2 + e[:, 2] ** 2)) < 0.012
    assert (dbg / "overlay.png").stat().st_size > 1000 and (dbg / "observations.csv").exists()


def test_a_readout_the_sample_cannot_tell_from_zero_is_pointed_out(annotated_sample,
                                                                    annotated_sample_self):
    """Without a camera file the sample's readout comes from its audio, 0 within 3 sigma
    (measured: 0.00 +- 1.82 ms): the warnings say to state a global shutter; with the camera
    file, which states 0, they do not."""
    r = annotated_sample_self.summary["readout"]
    assert r["readout_s"] <= 3 * r["sigma_s"] and r["sigma_s"] > 0
    assert any("--readout 0" in w for w in annotated_sample_self.summary["warnings"])
    assert not any("--readout 0" in w for w in annotated_sample.summary["warnings"])


def _write_video(path, frames):
    write_video(path, frames, np.arange(len(frames)) / 30, crf=18)


@pytest.fixture(scope="module")
def empty_floor():
    f = next(iter(read_frames(SAMPLE / "overhead.mp4")))  # before the first throw: no ball
    h, w = f.y.shape
    yuv = np.vstack([f.y, f.cb.reshape(-1, w), f.cr.reshape(-1, w)])
    import cv2

    return cv2.cvtColor(yuv, cv2.COLOR_YUV2BGR_I420)


def _fails(capsys, out, *args, match):
    rc = annotate(*args, "-o", out)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and match in err, err
    assert not out.exists()


def test_bad_inputs_one_line_exit_2_nothing_written(tmp_path, capsys, empty_floor):
    out = tmp_path / "b.csv"
    grid = SAMPLE / "grid.json"
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"garbage")
    _fails(capsys, out, bad, "--grid", grid, match="cannot open")
    _fails(capsys, out, tmp_path / "none.mp4", "--grid", grid, match="no such video")
    # tag ids that are not in the grid file
    doc = json.loads(grid.read_text())
    for t in doc["tags"]:
        t["id"] += 300
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    _fails(capsys, out, SAMPLE / "overhead.mp4", "--grid", other, match="not in grid.json")
    # a camera file for another image size
    cam = (SAMPLE / "overhead_camera.yaml").read_text().replace("640", "800")
    (tmp_path / "cam.yaml").write_text(cam)
    _fails(capsys, out, SAMPLE / "overhead.mp4", "--grid", grid, "--camera",
           tmp_path / "cam.yaml", match="video is 640x480")
    # no ball
    still = tmp_path / "still.mp4"
    _write_video(still, [empty_floor] * 12)
    _fails(capsys, out, still, "--grid", grid, match="no ball")
    # fewer than 4 usable corners: a blank picture
    blank = tmp_path / "blank.mp4"
    _write_video(blank, [np.full_like(empty_floor, 200)] * 4)
    _fails(capsys, out, blank, "--grid", grid, match="no grid tag")
    # the camera moved after 2 s
    moved = tmp_path / "moved.mp4"
    _write_video(moved, [empty_floor] * 50 + [np.roll(empty_floor, 6, axis=1)] * 14)
    _fails(capsys, out, moved, "--grid", grid, match="camera moved")


def test_force_and_merge_exclude_each_other(tmp_path, capsys):
    rc = annotate(SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json", "-o",
                  tmp_path / "b.csv", "--force", "--merge")
    assert rc == 2 and "exclude" in capsys.readouterr().err


def test_help_has_an_example(capsys):
    assert annotate("--help") == 0
    assert "annotate bounces overhead.mp4" in capsys.readouterr().out


@pytest.mark.skipif(shutil.which("true") is None, reason="")
def test_debug_folder_not_clobbered(tmp_path, capsys):
    d = tmp_path / "dbg"
    d.mkdir()
    (d / "keep.txt").write_text("x")
    rc = annotate(SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json", "-o",
                  tmp_path / "b.csv", "--debug", d)
    assert rc == 2 and (d / "keep.txt").exists()


def test_audio_option_is_an_enum_of_the_cli_spellings():
    from annotate.pipeline import AnnotateConfig, AudioMode

    option = next(p for p in cli.commands["bounces"].params if p.name == "audio")
    assert sorted(option.type.choices) == sorted(m.value for m in AudioMode)
    for mode in AudioMode:
        assert AnnotateConfig(video="v.mp4", grid="g.json", audio=mode.value).audio is mode
    with pytest.raises(ValueError, match="not-a-mode"):
        AnnotateConfig(video="v.mp4", grid="g.json", audio="not-a-mode")


@pytest.mark.parametrize("value, match", [("-0.01", "--readout"), ("nan", "--readout"),
                                          ("0.05", "--readout: the readout 0.05 s is longer "
                                                   "than a frame")])
def test_bad_readout_option_one_line_exit_2(tmp_path, capsys, value, match):
    _fails(capsys, tmp_path / "b.csv", SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json",
           "--readout", value, match=match)


def test_camera_file_readout_longer_than_a_frame_names_the_file(tmp_path, capsys):
    cam = tmp_path / "cam.yaml"
    text = (SAMPLE / "overhead_camera.yaml").read_text()
    cam.write_text(text.replace("rolling_shutter_readout_s: 0.", "rolling_shutter_readout_s: 0.05"))
    assert "0.05" in cam.read_text()
    _fails(capsys, tmp_path / "b.csv", SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json",
           "--camera", cam, match=f"{cam}: rolling_shutter_readout_s 0.05 s is longer than a frame")


def test_chroma_siting_choices_are_the_detectors():
    from annotate.ball import CHROMA_SITINGS

    for name in ("bounces", "review"):
        option = next(p for p in cli.commands[name].params if p.name == "chroma_siting")
        assert list(option.type.choices) == list(CHROMA_SITINGS)


def test_bad_chroma_siting_option_one_line_exit_2(tmp_path, capsys):
    _fails(capsys, tmp_path / "b.csv", SAMPLE / "overhead.mp4", "--grid", SAMPLE / "grid.json",
           "--chroma-siting", "topleft", match="--chroma-siting")


def test_chroma_siting_option_reaches_the_detector_and_the_summary(monkeypatch, tmp_path):
    """``--chroma-siting left`` is the detector's siting and the summary's ``video.chroma_siting``
    (the pipeline's run itself replaced: only the option's path is checked here)."""
    import annotate.pipeline as pipeline

    seen = {}

    def fake(cfg, progress=None):
        seen["cfg"] = cfg
        raise SystemExit(0)

    monkeypatch.setattr(pipeline, "annotate_bounces", fake)
    with pytest.raises(SystemExit):
        cli.main(["bounces", str(SAMPLE / "overhead.mp4"), "--grid", str(SAMPLE / "grid.json"),
                  "-o", str(tmp_path / "b.csv"), "--chroma-siting", "left"], standalone_mode=False)
    assert seen["cfg"].chroma_siting == "left"

"""The shipped JSON Schemas hold for the real outputs of every command.

Each command runs once, small (a tiny simulated scene, 100 throws, a few frames), in this
process; its ``--json`` document is validated against ``hitme.schemas.json_schema``. The
schemas themselves must be valid draft 2020-12 schemas, and docs/formats.md must name each.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from clitools import assert_schema, invoke
from conftest import SAMPLE, TINY_SCENE

from hitme.schemas import JSON_SCHEMAS, json_schema

jsonschema = pytest.importorskip("jsonschema")

ROOT = Path(__file__).resolve().parents[1]



def check(name: str, doc) -> None:
    """Validate ``doc`` against the schema ``name`` (a readable failure: the path and why)."""
    assert_schema(name, doc)


def run_json(prog: str, argv: list, capsys) -> dict:
    r = invoke(prog, [*argv, "--json"], capsys)
    assert r.code == 0, r.err
    return json.loads(r.out)


@pytest.mark.parametrize("name", JSON_SCHEMAS)
def test_every_schema_is_a_valid_schema_named_in_the_docs(name):
    schema = json_schema(name)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$id"] == f"{name}.schema.json" and "docs/formats.md" in schema["description"]
    assert f"{name}.schema.json" in (ROOT / "docs" / "formats.md").read_text(encoding="utf-8")


def test_an_unknown_schema_is_a_named_error():
    with pytest.raises(KeyError, match="no JSON Schema 'grid-json'"):
        json_schema("grid-json")


def test_the_schemas_catch_a_broken_document():
    grid = json.loads((SAMPLE / "grid.json").read_text())
    check("grid", grid)
    del grid["tags"][0]["corners_m"][3]
    with pytest.raises(AssertionError, match=r"\['tags', 0, 'corners_m'\]"):
        check("grid", grid)
    with pytest.raises(AssertionError, match="'cells' is a required property"):
        check("grid", {k: v for k, v in grid.items() if k != "cells"})


def test_grid_commands(tmp_path, capsys):
    check("grid-design", run_json("grid", ["design", "--fps", "30"], capsys))
    check("grid-design", run_json("grid", ["design", "--fps", "30", "--camera-resolution",
                                           "1920x1080", "--camera-height", "3.5"], capsys))
    check("grid-evaluate", run_json("grid", ["evaluate", "--size", "4", "--cells", "40",
                                             "--fps", "30"], capsys))
    check("grid-validate", run_json("grid", ["validate", "--size", "4", "--cells", "40",
                                             "--fps", "30", "--throws", "2000"], capsys))
    render = run_json("grid", ["render", "--size", "0.4", "--cells", "4", "--tag-size", "0.05",
                               "--tag-every", "2", "--page", "a3", "-o", tmp_path / "floor"],
                      capsys)
    check("grid-render", render)
    check("grid", json.loads(Path(render["grid_json"]).read_text()))


def test_annotate_bounces_with_and_without_a_camera(annotated_sample, annotated_sample_self):
    check("annotate-bounces", annotated_sample.summary)
    check("annotate-bounces", annotated_sample_self.summary)


def test_annotate_review_decisions(annotated_sample, tmp_path, capsys):
    bounces = shutil.copy(annotated_sample.bounces, tmp_path / "bounces.csv")
    decisions = tmp_path / "decisions.csv"
    decisions.write_text("throw,bounce,action,t_s,x_m,y_m\n1,1,reject,,,\n")
    check("annotate-review", run_json("annotate", ["review", bounces, "--decisions", decisions,
                                                   "-o", tmp_path / "reviewed.csv"], capsys))


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory):
    """A short tracking run of the sample's webcam (its --json summary and run.csv)."""
    folder = tmp_path_factory.mktemp("track")
    import contextlib
    import io

    from hitme.cli import run
    from track.cli import cli

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = run(cli, "track", ["run", str(SAMPLE / "webcam.mp4"), "--camera",
                                  str(SAMPLE / "webcam_camera.yaml"), "--stop", "90",
                                  "-o", str(folder / "run.csv"), "--json"])
    assert code == 0
    return folder / "run.csv", json.loads(out.getvalue())


def test_track_run_estimate_truth_and_report_compare(run_csv, tmp_path, capsys):
    path, summary = run_csv
    check("track-run", summary)
    bounces = SAMPLE / "truth_bounces.csv"
    check("estimate-truth", run_json("estimate", ["truth", bounces, "--at", path,
                                                  "-o", tmp_path / "truth.csv"], capsys))
    check("estimate-truth", run_json("estimate", ["truth", bounces, "--rate", "50", "--drag",
                                                  "0.02", "--check-mc", "50",
                                                  "-o", tmp_path / "mc.csv"], capsys))
    r = invoke("report", ["compare", path, "--bounces", bounces, "--camera",
                          SAMPLE / "webcam_camera.yaml", "--bootstrap", "20", "-o",
                          tmp_path / "r.pdf", "--json", tmp_path / "metrics.json"], capsys)
    assert r.code == 0, r.err
    check("report-compare", json.loads((tmp_path / "metrics.json").read_text()))


def test_track_calibration_histogram_and_focal_curves(tmp_path, capsys):
    from test_track_calibrate import PATTERN, SQUARE, _board_view

    from track.pinhole import FocalCurves
    from track.synthetic import render_disc

    img = render_disc((200, 160), (100.0, 80.0), 30.0, shading=0.0)
    mask = np.zeros((160, 200), np.uint8)
    cv2.circle(mask, (100, 80), 28, 255, -1)
    cv2.imwrite(str(tmp_path / "ball.png"), img)
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    check("track-train-histogram", run_json("track", [
        "train-histogram", tmp_path / "ball.png", "--masks", tmp_path / "mask.png",
        "-o", tmp_path / "h.npz"], capsys))
    check("track-calibrate-ball", run_json("track", [
        "calibrate", "ball", tmp_path / "ball.png", "--depth-m", "2", "--histogram",
        tmp_path / "h.npz", "-o", tmp_path / "cam.yaml"], capsys))
    poses = [([0.1, -0.2, 0.05], [-0.12, -0.07, 0.55]), ([-0.25, 0.1, 0.0], [-0.1, -0.08, 0.6]),
             ([0.3, 0.25, -0.1], [-0.15, -0.05, 0.65])]
    views = []
    for i, (r, t) in enumerate(poses):
        views.append(tmp_path / f"board{i}.png")
        cv2.imwrite(str(views[-1]), _board_view(r, np.array(t)))
    check("track-calibration", run_json("track", [
        "calibrate", "chessboard", *views, "--pattern", f"{PATTERN[0]}x{PATTERN[1]}",
        "--square-m", str(SQUARE), "-o", tmp_path / "board.yaml"], capsys))
    truth = FocalCurves()
    r_px = np.linspace(20.0, 44.0, 24)
    y = 0.17 * truth.depth(r_px) / r_px
    xp, zp = np.linspace(-250, 250, 24), np.linspace(200, -200, 24)
    pd.DataFrame({"u_px": 320 + xp, "v_px": 240 - zp, "r_px": r_px,
                  "x_m": y * xp / truth.lateral(xp), "y_m": y,
                  "z_m": y * zp / truth.lateral(zp)}).to_csv(tmp_path / "m.csv", index=False)
    doc = run_json("track", ["fit-focal", tmp_path / "m.csv", "--principal", "320", "240",
                             "-o", tmp_path / "curves.json"], capsys)
    check("track-fit-focal", doc)
    check("track-fit-focal", json.loads((tmp_path / "curves.json").read_text()))


def test_avoid_commands(capsys):
    check("avoid-compare", run_json("avoid", ["compare", "--trajectories", "100",
                                              "--baseline-trajectories", "10", "-R", "0.1"],
                                    capsys))
    check("avoid-decide", run_json("avoid", ["decide", "--position", "0", "2", "0.5",
                                             "--velocity", "0", "-5", "1.5"], capsys))


def test_simulate_and_campaign(tmp_path, capsys):
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY_SCENE)
    exp = run_json("simulate", ["experiment", "-o", tmp_path / "exp", "--config", toml], capsys)
    check("simulate-experiment", exp)
    check("grid", json.loads((tmp_path / "exp" / "grid.json").read_text()))
    sim = run_json("simulate", ["campaign", "-o", tmp_path / "sim", "--experiments", "1",
                                "--config", toml], capsys)
    check("simulate-campaign", sim)
    plan = run_json("campaign", ["run", sim["manifest"], "-o", tmp_path / "out", "--dry-run"],
                    capsys)
    check("campaign-run", plan)
    assert plan["to_run"]


@pytest.mark.slow
def test_a_whole_campaign_run(tmp_path, capsys):
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY_SCENE)
    sim = run_json("simulate", ["campaign", "-o", tmp_path / "sim", "--experiments", "1",
                                "--config", toml], capsys)
    r = invoke("campaign", ["run", sim["manifest"], "-o", tmp_path / "out", "--serial",
                            "--bootstrap", "20", "--json"], capsys)
    assert r.code in (0, 1), r.err
    check("campaign-run", json.loads(r.out))
    check("campaign-run", json.loads((tmp_path / "out" / ".campaign" / "last-run.json")
                                     .read_text()))

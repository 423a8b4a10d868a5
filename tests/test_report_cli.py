"""`report compare` end to end on a simulated-like experiment, and its bad-input contract."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import estimate.truth as est
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M
from hitme.camera import RobotPose
from hitme.cli import run as run_cli
from hitme.errors import OutputError, OverwriteError
from reports.cli import cli
from reports.compare import CompareConfig, OutputRequest, compare
from reports.synthetic import make_flights, tracker_run, truth_at

REPO_SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"

FLIGHTS = make_flights(4, 3, seed=0)
T0, T1 = FLIGHTS.span_s
POSE = RobotPose(np.array([0.0, 0.0, 0.12]), np.radians(45), np.radians(4), 0.0)
POSE_ARG = "0,0,0.12,45,4,0"
OFFSET = 0.137


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    d = tmp_path_factory.mktemp("exp")
    truth_at(FLIGHTS, np.arange(T0, T1, 1 / 200)).to_csv(d / "truth.csv", index=False)
    tracker_run(FLIGHTS, POSE, offset_s=OFFSET, depth_sigma_per_m2=0.03, seed=1).to_csv(
        d / "run_A.csv", index=False)
    tracker_run(FLIGHTS, POSE, offset_s=OFFSET, depth_sigma_per_m2=0.01, velocities=True,
                seed=2).to_csv(d / "run_B.csv", index=False)
    return d


def _report(argv, capsys):
    code = run_cli(cli, "report", ["compare", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_end_to_end(experiment, tmp_path, capsys):
    d = experiment
    code, out, err = _report(
        [d / "run_A.csv", d / "run_B.csv", "--truth", d / "truth.csv", "--camera-pose", POSE_ARG,
         "--estimate-offset", "-o", tmp_path / "report.pdf", "--json-out", tmp_path / "m.json",
         "--table", tmp_path / "t.tex", "--table", tmp_path / "t.md", "--table",
         tmp_path / "t.csv", "--preview", tmp_path / "p1.png", "--bootstrap", "300"], capsys)
    assert code == 0, err
    assert "position_error" in out and "clock offset" in out
    pdf = (tmp_path / "report.pdf").read_bytes()
    assert pdf.startswith(b"%PDF") and pdf.count(b"/Type /Page\n") + pdf.count(
        b"/Type /Page ") >= 6
    assert (tmp_path / "p1.png").read_bytes().startswith(b"\x89PNG")
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["ddof"] == 1 and m["version"]
    assert {i["role"] for i in m["inputs"]} == {"truth", "run"}
    assert all(len(i["sha256"]) == 64 for i in m["inputs"])
    for name in ("run_A", "run_B"):
        r = m["runs"][name]
        for key in ("position_error", "position_error_var", "delta_v", "v_error", "v_error_var"):
            assert np.isfinite(r[key])
        assert abs(r["time_offset_s"] - OFFSET) < max(4 * r["time_offset_se_s"], 0.005)
        assert r["n_excluded_outside_flights"] > 0
    a, b = m["runs"]["run_A"], m["runs"]["run_B"]
    assert a["velocity_source"] == "backward Euler" and b["velocity_source"] == "run"
    # run_B's velocities carry N(0, 0.3) noise per axis in frame P: rotated into G the
    # error stays 0.3 * E|chi_3| = 0.479 m/s (unrotated it would be metres per second)
    assert b["v_error"] == pytest.approx(0.3 * 2 * np.sqrt(2 / np.pi), rel=0.15)
    assert b["position_error"] < a["position_error"]
    pair = m["paired_differences"][0]
    assert pair["a"] == "run_A" and pair["position_error"]["verdict"] == "run_B lower"
    tex = (tmp_path / "t.tex").read_text()
    assert r"run\_A" in tex and "run_A" not in tex.replace(r"run\_A", "")
    md = (tmp_path / "t.md").read_text()
    assert "| position_error | m |" in md and "| run_A − run_B | delta_v |" not in md
    table = pd.read_csv(tmp_path / "t.csv")
    row = table[(table.metric == "position_error") & (table.run == "run_A")]
    assert row["value"].iloc[0] == pytest.approx(a["position_error"], rel=1e-6)


def test_frame_g_gives_the_same_scores_as_frame_p_with_its_pose(experiment, tmp_path):
    run = pd.read_csv(experiment / "run_A.csv")
    g = POSE.paper_to_grid(run[["x_m", "y_m", "z_m"]].to_numpy())
    run[["x_m", "y_m", "z_m"]] = g
    run.to_csv(tmp_path / "run_g.csv", index=False)
    common = dict(truth=experiment / "truth.csv", time_offset_s=OFFSET, n_bootstrap=50,
                  camera_pose=POSE)
    rp = compare(CompareConfig(runs=(experiment / "run_A.csv",), **common)).runs[0]
    rg = compare(CompareConfig(runs=(tmp_path / "run_g.csv",), frame="G", **common)).runs[0]
    for key in ("position_error", "v_error", "along_ray_error", "n_far"):
        assert rg.metrics[key].value == pytest.approx(rp.metrics[key].value, rel=1e-9)


@pytest.mark.parametrize("yaw_deg", [45.0, 160.0])
def test_align_recovers_the_pose_and_says_so(experiment, tmp_path, yaw_deg):
    """From the default pose (yaw 45°), even for a camera looking elsewhere."""
    pose = RobotPose(np.array([0.3, -0.2, 0.12]), np.radians(yaw_deg), np.radians(4), 0.0)
    tracker_run(FLIGHTS, pose, offset_s=OFFSET, depth_sigma_per_m2=0.01, seed=2).to_csv(
        tmp_path / "run.csv", index=False)
    res = compare(CompareConfig(runs=(tmp_path / "run.csv",), truth=experiment / "truth.csv",
                                align=True, estimate_offset=True, n_bootstrap=0))
    r = res.runs[0]
    assert r.placement.source == "aligned" and "hides error" in r.placement.describe()
    assert not any("no --camera-pose" in w for w in res.warnings)
    rot_err = np.degrees(np.arccos(np.clip(
        (np.trace(r.placement.pose.rotation_g_from_p().T @ pose.rotation_g_from_p()) - 1) / 2,
        -1, 1)))
    assert rot_err < 1.0
    assert np.linalg.norm(r.placement.pose.position_m - pose.position_m) < 0.05
    assert abs(r.offset.offset_s - OFFSET) < 0.01


def test_default_pose_is_warned(experiment):
    res = compare(CompareConfig(runs=(experiment / "run_A.csv",), truth=experiment / "truth.csv",
                                time_offset_s=OFFSET, n_bootstrap=0))
    assert any("no --camera-pose" in w for w in res.warnings)


def test_bounces_source(experiment, tmp_path):
    FLIGHTS.bounces().to_csv(tmp_path / "bounces.csv", index=False)
    res = compare(CompareConfig(runs=(experiment / "run_A.csv",), bounces=tmp_path / "bounces.csv",
                                camera_pose=POSE, estimate_offset=True, n_bootstrap=50))
    r = res.runs[0]
    assert r.truth_mode == "bounces" and abs(r.offset.offset_s - OFFSET) < 0.01
    assert res.inputs[0][0] == "bounces"
    oracle = truth_at(FLIGHTS, r.associated.t_s)  # hitme.ballistics at the same instants
    assert len(oracle) == r.associated.n
    # the centre D/2 above the floor points (the default diameter): the flights' z shifted
    np.testing.assert_allclose(r.associated.position_true_m,
                               oracle[["x_m", "y_m", "z_m"]] + [0, 0, 0.5 * DEFAULT_BALL_DIAMETER_M],
                               atol=1e-9)
    np.testing.assert_allclose(r.associated.velocity_true_mps,
                               oracle[["vx_mps", "vy_mps", "vz_mps"]], atol=1e-9)


def _bad(tmp_path, experiment, text=None, extra=(), run_name="bad.csv"):
    if text is not None:
        (tmp_path / run_name).write_text(text)
    run = tmp_path / run_name if text is not None else experiment / "run_A.csv"
    return [run, "--truth", experiment / "truth.csv", "--camera-pose", POSE_ARG,
            "--time-offset", str(OFFSET), "-o", tmp_path / "out.pdf", "--json-out",
            tmp_path / "out.json", *extra]


def _good_text(experiment):
    return (experiment / "run_A.csv").read_text()


@pytest.mark.parametrize("case, pattern", [
    ("missing", "missing column"),
    ("nan_strict", "--strict"),
    ("unsorted", "backwards"),
    ("duplicate", "duplicate timestamp"),
    ("mm", "--units mm"),
    ("no_overlap", "no overlap"),
    ("both_truths", "exactly one"),
    ("table_format", "table format"),
    ("camera_and_pose", "give --camera or --camera-pose, not both"),
])
def test_bad_input_is_one_line_exit_2_and_no_output(experiment, tmp_path, capsys, case, pattern):
    lines = _good_text(experiment).splitlines()
    text, extra = None, ()
    if case == "missing":
        text = "\n".join(",".join(line.split(",")[:3]) for line in lines)
    elif case == "nan_strict":
        lines[20] = "nan," + ",".join(lines[20].split(",")[1:])
        text, extra = "\n".join(lines), ("--strict",)
    elif case == "unsorted":
        lines[20], lines[21] = lines[21], lines[20]
        text = "\n".join(lines)
    elif case == "duplicate":
        lines[21] = lines[20]
        text = "\n".join(lines)
    elif case == "mm":
        run = pd.read_csv(experiment / "run_A.csv")
        run[["x_m", "y_m", "z_m"]] *= 1000
        text = run.to_csv(index=False)
    elif case == "no_overlap":
        extra = ("--time-offset", "500")
    elif case == "both_truths":
        extra = ("--bounces", experiment / "truth.csv")
    elif case == "table_format":
        extra = ("--table", tmp_path / "t.docx")
    elif case == "camera_and_pose":
        extra = ("--camera", REPO_SAMPLE / "webcam_camera.yaml")
    code, out, err = _report(_bad(tmp_path, experiment, text, extra), capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and pattern in err, err
    assert not (tmp_path / "out.pdf").exists() and not (tmp_path / "out.json").exists()


def test_a_camera_file_without_a_pose_is_one_line(experiment, tmp_path, capsys):
    from hitme.camerafile import load_camera, save_camera

    cam = load_camera(REPO_SAMPLE / "webcam_camera.yaml")
    nopose = tmp_path / "nopose.yaml"
    save_camera(nopose, dataclasses.replace(cam, rvec=None, tvec=None))
    argv = [experiment / "run_A.csv", "--truth", experiment / "truth.csv", "--camera", nopose,
            "-o", tmp_path / "out.pdf"]
    code, _, err = _report(argv, capsys)
    assert code == 2 and err.count("\n") == 1 and "has no pose" in err and "nopose.yaml" in err
    assert not (tmp_path / "out.pdf").exists()


def test_nan_rows_are_warned_and_dropped(experiment, tmp_path):
    lines = _good_text(experiment).splitlines()
    lines[20] = lines[20].split(",")[0] + ",,1,1"
    (tmp_path / "nan.csv").write_text("\n".join(lines))
    res = compare(CompareConfig(runs=(tmp_path / "nan.csv",), truth=experiment / "truth.csv",
                                camera_pose=POSE, time_offset_s=OFFSET, n_bootstrap=0))
    assert res.runs[0].run.dropped_rows == 1
    assert any("dropped 1 of" in w for w in res.warnings)


def test_existing_outputs_are_not_overwritten(experiment, tmp_path, capsys):
    (tmp_path / "out.pdf").write_bytes(b"precious")
    code, _, err = _report(_bad(tmp_path, experiment), capsys)
    assert code == 2 and "--force" in err
    assert (tmp_path / "out.pdf").read_bytes() == b"precious"
    with pytest.raises(OverwriteError):
        OutputRequest(pdf=tmp_path / "out.pdf").check()
    OutputRequest(pdf=tmp_path / "out.pdf", force=True).check()
    with pytest.raises(OutputError, match="must differ from the inputs"):
        OutputRequest(pdf=experiment / "truth.csv", force=True).check((experiment / "truth.csv",))


def test_truth_from_estimate_at_the_run_times_is_used_exactly(experiment, tmp_path):
    """`estimate truth --at run.csv --time-offset S` echoes the run's times in t_s and puts the
    truth clock in t_truth_s; with the same offset the report uses those samples as they are."""
    run = pd.read_csv(experiment / "run_A.csv")
    table = est.sample_truth(FLIGHTS.bounces(), run["t_s"].to_numpy(), time_offset_s=OFFSET)
    table.to_csv(tmp_path / "truth_at.csv", index=False, float_format="%.15g")
    cfg = dict(runs=(experiment / "run_A.csv",), truth=tmp_path / "truth_at.csv",
               camera_pose=POSE, n_bootstrap=0)
    res = compare(CompareConfig(time_offset_s=OFFSET, **cfg))
    r = res.runs[0]
    assert r.truth_mode == "exact" and r.associated.n == len(table) and not res.warnings
    np.testing.assert_allclose(r.associated.position_true_m, table[["x_m", "y_m", "z_m"]])
    dense_res = compare(CompareConfig(runs=cfg["runs"], truth=experiment / "truth.csv",
                                      camera_pose=POSE, n_bootstrap=0, time_offset_s=OFFSET))
    dense = dense_res.runs[0]
    assert dense.truth_mode == "ballistic"
    assert not dense_res.warnings  # regression: no t_truth_s column, no clock-offset warning
    assert r.metrics["position_error"].value == pytest.approx(
        dense.metrics["position_error"].value, rel=0.02)
    forgot = compare(CompareConfig(**cfg))
    assert any("--time-offset 0.137" in w for w in forgot.warnings)


def test_json_on_stdout_and_many_runs(experiment, tmp_path, capsys):
    runs = []
    for i in range(4):  # four runs: title and table flow onto more pages, six paired differences
        p = tmp_path / f"trk{i}.csv"
        tracker_run(FLIGHTS, POSE, offset_s=OFFSET, depth_sigma_per_m2=0.01 * (i + 1),
                    seed=20 + i).to_csv(p, index=False)
        runs.append(p)
    code, out, err = _report([*runs, "--truth", experiment / "truth.csv", "--camera-pose",
                              POSE_ARG, "--time-offset", OFFSET, "-o", tmp_path / "r.pdf",
                              "--json", "--bootstrap", "100"], capsys)
    assert code == 0, err
    m = json.loads(out)
    assert list(m["runs"]) == ["trk0", "trk1", "trk2", "trk3"]
    assert len(m["paired_differences"]) == 6
    assert m["settings"]["time_offset_s"] == OFFSET
    assert (tmp_path / "r.pdf").read_bytes().startswith(b"%PDF")
    errors = [m["runs"][f"trk{i}"]["position_error"] for i in range(4)]
    assert errors == sorted(errors)  # noisier depth, larger error


def test_an_estimated_offset_widens_the_truth_sigma(experiment):
    res = compare(CompareConfig(runs=(experiment / "run_A.csv",), truth=experiment / "truth.csv",
                                camera_pose=POSE, estimate_offset=True, n_bootstrap=0))
    a, se = res.runs[0].associated, res.runs[0].offset.se_s
    assert se > 0
    np.testing.assert_allclose(a.sigma_position_m, np.hypot(0.01, a.velocity_true_mps * se))
    np.testing.assert_allclose(a.sigma_velocity_mps[:, 2], np.hypot(0.05, 9.81 * se))
    np.testing.assert_allclose(a.sigma_velocity_mps[:, :2], 0.05)


def test_the_report_must_be_named_pdf_regression(tmp_path, capsys):
    """Review finding: `-o r.txt` wrote a PDF named .txt."""
    from hitme.cli import run as run_cli
    from reports.cli import cli as report_cli

    run = tmp_path / "run.csv"
    run.write_text("t_s,x_m,y_m,z_m\n0,1,1,0\n0.1,1,1,0\n")
    code = run_cli(report_cli, "report", ["compare", str(run), "--bounces", str(run),
                                          "-o", str(tmp_path / "r.txt")])
    err = capsys.readouterr().err
    assert code == 2 and ".pdf" in err and not (tmp_path / "r.txt").exists()

"""`report compare` with other tools' files and for other tools: per-sample export, TUM for
evo, a tracker on the Unix epoch clock, hand-clicked bounces, absurd values, ``--json``.

Everything runs on the bundled sample (data/sample/): the run is the simulator's exact
webcam-frame truth in frame G plus N(0, 3 cm) per axis, the truth the sample's exact bounces.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import warnings
import zipfile
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from clitools import assert_refused, invoke, snapshot

from hitme.cli import run as run_cli
from hitme.tables import load_bounces, load_run
from reports.cli import cli as report_cli
from reports.compare import CompareConfig, compare
from reports.exports import evo_commands

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
CAMERA = SAMPLE / "webcam_camera.yaml"
BOUNCES = SAMPLE / "truth_bounces.csv"
EPOCH_S = 1.7e9


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("interop")
    web = pd.read_csv(SAMPLE / "truth_trajectory.csv").query("camera == 'webcam'")
    p = web[["x_m", "y_m", "z_m"]].to_numpy() + np.random.default_rng(0).normal(
        0.0, 0.03, (len(web), 3))
    run = pd.DataFrame({"t_s": web["t_s"].to_numpy(), "x_m": p[:, 0], "y_m": p[:, 1],
                        "z_m": p[:, 2]})
    run.to_csv(d / "run.csv", index=False, float_format="%.17g")
    run.assign(t_s=run["t_s"] + EPOCH_S).to_csv(d / "epoch.csv", index=False,
                                               float_format="%.17g")
    return d


def _args(run: Path, out: Path, *extra) -> list:
    return ["compare", run, "--bounces", BOUNCES, "--ball-diameter", "0.17", "--frame", "G",
            "--camera", CAMERA, "-o", out / "r.pdf", "--bootstrap", "50", *extra]


@pytest.fixture(scope="module")
def exported(runs, tmp_path_factory):
    """One ``report compare`` writing every export (a PDF costs seconds: rendered once)."""
    out = tmp_path_factory.mktemp("exported")
    code = run_cli(report_cli, "report", [str(a) for a in _args(
        runs / "run.csv", out, "--export-samples", out / "errors.csv", "--export-tum",
        out / "tum", "--json-out", out / "m.json")])
    assert code == 0
    return out


def test_exported_samples_are_what_the_metrics_are_statistics_of(exported):
    e = pd.read_csv(exported / "errors.csv")
    m = json.loads((exported / "m.json").read_text())["runs"]["run"]
    assert len(e) == m["n_associated"] == 101 and set(e["run"]) == {"run"}
    pe = e["position_error_m"].to_numpy()
    np.testing.assert_allclose(pe, np.linalg.norm(e[["ex_m", "ey_m", "ez_m"]], axis=1), rtol=1e-12)
    np.testing.assert_allclose(e["ex_m"], e["x_est_m"] - e["x_true_m"], atol=1e-13)
    assert pe.mean() == pytest.approx(m["position_error"], rel=1e-12)
    assert pe.var(ddof=1) == pytest.approx(m["position_error_var"], rel=1e-9)
    ve = e["velocity_error_mps"].dropna()
    assert len(ve) == m["metrics"]["n_velocity"] and ve.mean() == pytest.approx(m["v_error"],
                                                                                 rel=1e-12)
    assert e["delta_v_bound_mps"].mean() == pytest.approx(m["delta_v"], rel=1e-12)
    assert e["ex_m"].mean() == pytest.approx(m["metrics"]["bias_x"], rel=1e-9)
    for band in ("near", "medium", "far"):
        rows = e[e["range_band"] == band]
        assert len(rows) == m["metrics"][f"n_{band}"]
        if len(rows):
            assert rows["position_error_m"].mean() == pytest.approx(
                m["metrics"][f"position_error_{band}"], rel=1e-12)
    # the truth's sigma and the run's own clock are there too
    assert (e["sigma_x_m"] == 0).all()  # the sample's exact bounces: sigma 0
    np.testing.assert_allclose(e["t_run_s"], e["t_s"], atol=1e-12)  # --time-offset 0


def _tum(path: Path) -> np.ndarray:
    return np.loadtxt(path, comments="#")


def test_tum_files_round_trip_and_give_the_mean_position_error(runs, exported, tmp_path, capsys):
    truth, est = _tum(exported / "tum" / "truth_run.tum"), _tum(exported / "tum" / "run.tum")
    e = pd.read_csv(exported / "errors.csv")
    np.testing.assert_array_equal(truth[:, 0], est[:, 0])
    np.testing.assert_allclose(truth[:, 0], e["t_s"], atol=1e-9)
    np.testing.assert_allclose(truth[:, 1:4], e[["x_true_m", "y_true_m", "z_true_m"]], atol=1e-11)
    np.testing.assert_allclose(est[:, 1:4], e[["x_est_m", "y_est_m", "z_est_m"]], atol=1e-11)
    assert (truth[:, 4:] == [0, 0, 0, 1]).all() and (est[:, 4:] == [0, 0, 0, 1]).all()
    ape = np.linalg.norm(truth[:, 1:4] - est[:, 1:4], axis=1).mean()
    assert ape == pytest.approx(e["position_error_m"].mean(), abs=1e-9)
    # an existing TUM file is not replaced without --force, and nothing else is written
    before = snapshot(tmp_path, exported)
    res = invoke("report", [*_args(runs / "run.csv", tmp_path), "--export-tum",
                            exported / "tum"], capsys)
    assert_refused(res, "truth_run.tum", "--force", before=before, folders=(tmp_path, exported))


EVO_APE = shutil.which("evo_ape") or (str(Path(sys.executable).with_name("evo_ape"))
                                      if Path(sys.executable).with_name("evo_ape").exists()
                                      else None)


@pytest.mark.skipif(EVO_APE is None, reason="evo is not installed (pip install evo)")
def test_evo_ape_on_the_exported_files_equals_the_mean_position_error(exported, tmp_path):
    ours = json.loads((exported / "m.json").read_text())["runs"]["run"]["position_error"]
    argv = evo_commands(SimpleNamespace(runs=[SimpleNamespace(name="run")]), exported / "tum")[0]
    argv = argv.split()
    argv[0] = EVO_APE
    proc = subprocess.run([*argv, "--save_results", str(tmp_path / "ape.zip"), "--no_warnings"],
                          capture_output=True, text=True, timeout=120,
                          env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin",
                               "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr + proc.stdout
    with zipfile.ZipFile(tmp_path / "ape.zip") as z:
        stats = json.load(io.TextIOWrapper(z.open("stats.json")))
    assert abs(stats["mean"] - ours) < 1e-9


def test_a_tracker_on_the_unix_epoch_clock_gets_the_same_offset_corrected_result(runs):
    common = dict(bounces=BOUNCES, ball_diameter_m=0.17, frame="G", estimate_offset=True,
                  n_bootstrap=0)
    plain = compare(CompareConfig(runs=(runs / "run.csv",), **common)).runs[0]
    epoch = compare(CompareConfig(runs=(runs / "epoch.csv",), **common)).runs[0]
    assert abs(plain.offset.offset_s) < 0.01 and plain.offset.coarse_s == 0.0
    assert abs(epoch.offset.coarse_s + EPOCH_S) < 0.05
    assert abs((epoch.offset.offset_s + EPOCH_S) - plain.offset.offset_s) < 1e-6
    assert epoch.offset.se_s == pytest.approx(plain.offset.se_s, abs=1e-6)
    assert epoch.associated.n == plain.associated.n
    for key in ("position_error", "v_error", "position_error_var"):
        assert epoch.metrics[key].value == pytest.approx(plain.metrics[key].value, rel=1e-5)
    # without --estimate-offset the epoch clock is the usual one-line refusal
    from reports.errors import AssociationError

    with pytest.raises(AssociationError, match="no overlap in time"):
        compare(CompareConfig(runs=(runs / "epoch.csv",), **{**common, "estimate_offset": False}))


@pytest.fixture(scope="module")
def clicks(runs) -> Path:
    """The sample's bounces as a hand-clicked list: t_s, x_m, y_m only."""
    p = runs / "clicks.csv"
    pd.read_csv(BOUNCES)[["t_s", "x_m", "y_m"]].to_csv(p, index=False, float_format="%.17g")
    return p


def test_hand_clicked_bounces_take_default_sigmas(clicks):
    table = load_bounces(clicks, default_sigma_m=0.005, default_sigma_s=0.002)
    full = pd.read_csv(BOUNCES)
    assert len(table) == len(full) and (table.rows["source"] == "manual").all()
    assert (table.rows["sigma_x_m"] == 0.005).all() and (table.rows["sigma_t_s"] == 0.002).all()
    assert (table.rows["throw"] == 1).all()
    assert table.rows["bounce"].tolist() == list(range(1, len(full) + 1))  # time order
    np.testing.assert_allclose(table.rows["t_s"], np.sort(full["t_s"]))


def test_report_with_default_sigmas_scores_the_positions_of_the_full_file(runs, clicks):
    """One throw of the sample clicked by hand: the positions are the complete file's, the
    truth's sigma is the one given."""
    one = pd.read_csv(BOUNCES).query("throw == 1")
    one.to_csv(runs / "one.csv", index=False, float_format="%.17g")
    one[["t_s", "x_m", "y_m"]].to_csv(runs / "one_clicks.csv", index=False, float_format="%.17g")
    common = dict(runs=(runs / "run.csv",), ball_diameter_m=0.17, frame="G", n_bootstrap=0)
    full = compare(CompareConfig(bounces=runs / "one.csv", **common)).runs[0]
    hand = compare(CompareConfig(bounces=runs / "one_clicks.csv", default_sigma_m=0.005,
                                 default_sigma_s=0.002, **common)).runs[0]
    assert hand.associated.n == full.associated.n > 20
    assert hand.metrics["position_error"].value == pytest.approx(
        full.metrics["position_error"].value, rel=1e-12)
    assert (full.associated.sigma_position_m == 0).all()
    assert (hand.associated.sigma_position_m[:, :2] > 0.001).all()


@pytest.mark.parametrize("given, named", [
    ((), ("--default-sigma-mm", "--default-sigma-ms")),
    (("--default-sigma-mm", "5"), ("--default-sigma-ms",)),
])
def test_hand_clicked_bounces_without_the_options_are_refused(runs, clicks, tmp_path, capsys,
                                                              given, named):
    before = snapshot(tmp_path, runs)
    res = invoke("report", ["compare", runs / "run.csv", "--bounces", clicks, "--frame", "G",
                            "-o", tmp_path / "r.pdf", *given], capsys)
    assert_refused(res, "clicks.csv", *named, before=before, folders=(tmp_path, runs))
    res = invoke("estimate", ["truth", clicks, "-o", tmp_path / "truth.csv", *given], capsys)
    assert_refused(res, "clicks.csv", *named, before=before, folders=(tmp_path, runs))


def test_estimate_truth_reads_hand_clicked_bounces_with_default_sigmas(runs, tmp_path, capsys):
    one = pd.read_csv(BOUNCES).query("throw == 2")[["t_s", "x_m", "y_m"]]
    one.to_csv(tmp_path / "clicks.csv", index=False, float_format="%.17g")
    res = invoke("estimate", ["truth", tmp_path / "clicks.csv", "-o", tmp_path / "t.csv",
                              "--rate", "50",
                              "--default-sigma-mm", "5", "--default-sigma-ms", "2"], capsys)
    assert res.code == 0, res.err
    t = pd.read_csv(tmp_path / "t.csv")
    assert len(t) > 50 and (t["sigma_x_m"] > 0).all() and np.isfinite(t[["x_m", "z_m"]]).all().all()


def test_one_absurd_value_is_dropped_with_one_warning_and_no_runtime_warning(runs, tmp_path,
                                                                            capsys):
    """Issue 16, item 11: x = 1e300 in one row made every position metric n/a."""
    run = pd.read_csv(runs / "run.csv")
    run.loc[40, "x_m"] = 1e300
    run.to_csv(tmp_path / "absurd.csv", index=False, float_format="%.17g")
    run.drop(index=40).to_csv(tmp_path / "clean.csv", index=False, float_format="%.17g")
    with warnings.catch_warnings():  # a RuntimeWarning (numpy's overflow) fails the command
        warnings.simplefilter("error", RuntimeWarning)
        res = invoke("report", _args(tmp_path / "absurd.csv", tmp_path, "--table",
                                     tmp_path / "t.csv"), capsys)
    assert res.code == 0, res.err
    assert "RuntimeWarning" not in res.err and "Traceback" not in res.err
    assert all(": warning:" in ln for ln in res.err.splitlines() if ln.strip()), res.err
    lines = [ln for ln in res.err.splitlines() if "absurd.csv" in ln and "1000 m" in ln]
    assert len(lines) == 1 and "data row 41" in lines[0], res.err
    table = pd.read_csv(tmp_path / "t.csv").query("run == 'absurd'").set_index("metric")
    clean = compare(CompareConfig(runs=(tmp_path / "clean.csv",), bounces=BOUNCES,
                                  ball_diameter_m=0.17, frame="G", n_bootstrap=0)).runs[0]
    assert table.loc["position_error", "value"] == pytest.approx(
        clean.metrics["position_error"].value, rel=1e-8)


def test_absurd_velocities_and_strict(tmp_path):
    p = tmp_path / "v.csv"
    p.write_text("t_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps\n0,0,2,1,1,0,0\n0.1,0,2,1,5e4,0,0\n"
                 "0.2,0,2,1,1,0,0\n0.3,2e3,2,1,1,0,0\n")
    with np.errstate(all="raise"):
        run = load_run(p)
    assert run.n == 3 and run.dropped_rows == 1 and run.dropped_velocity_rows == 1
    assert np.isnan(run.velocity_mps[1]).all() and np.isfinite(run.velocity_mps[[0, 2]]).all()
    assert any("data row 4" in w and "1000 m" in w for w in run.warnings)
    assert any("data row 2" in w and "1000 m/s" in w for w in run.warnings)
    from hitme.errors import RunFileError

    with pytest.raises(RunFileError, match="absurd.*--strict"):
        load_run(p, strict=True)
    # millimetres are still told apart from corrupt values: the median decides first
    mm = tmp_path / "mm.csv"
    mm.write_text("t_s,x_m,y_m,z_m\n0,0,2000,1000\n0.1,0,2100,1000\n0.2,0,2200,900\n")
    with pytest.raises(RunFileError, match="millimetres"):
        load_run(mm)


def test_json_is_a_flag_and_json_out_a_file(runs, exported, tmp_path, capsys):
    res = invoke("report", [*_args(runs / "run.csv", tmp_path), "--json", "--export-tum",
                            tmp_path / "tum"], capsys)
    assert res.code == 0, res.err
    doc = json.loads(res.out)  # nothing but the JSON on stdout
    assert doc["runs"]["run"]["n_associated"] == 101
    assert json.loads((exported / "m.json").read_text())["runs"] == doc["runs"]
    assert doc["evo_commands"] == [f"evo_ape tum {tmp_path / 'tum' / 'truth_run.tum'} "
                                   f"{tmp_path / 'tum' / 'run.tum'}"]
    # the deprecated forms that cannot be mistaken for a run still work, with a warning
    res = invoke("report", [*_args(runs / "run.csv", tmp_path), "--json",
                            tmp_path / "old.json", "--force"], capsys)
    assert res.code == 0 and (tmp_path / "old.json").is_file(), res.err
    assert "deprecated" in res.err and "--json-out" in res.err


def test_the_deprecated_json_forms_are_rewritten_and_nothing_else(capsys):
    from reports.cli import _legacy_json

    assert _legacy_json(["r.csv", "--json", "m.json", "-o", "r.pdf"]) == [
        "r.csv", "--json-out", "m.json", "-o", "r.pdf"]
    assert _legacy_json(["--json=x/m.json", "r.csv"]) == ["--json-out", "x/m.json", "r.csv"]
    assert _legacy_json(["--json=out", "r.csv"]) == ["--json-out", "out", "r.csv"]
    assert _legacy_json(["--json", "-", "r.csv"]) == ["--json", "r.csv"]
    assert capsys.readouterr().err.count("deprecated") == 4
    for same in (["--json", "r.csv"], ["r.csv", "--json"], ["--json", "--truth", "t.json"]):
        assert _legacy_json(same) == same


def test_the_coarse_alignment_finds_a_large_offset_of_synthetic_runs():
    from reports.clock import coarse_offset, estimate_offset
    from reports.synthetic import make_flights, truth_at

    fl = make_flights(3, 3, seed=0)
    truth_tab = truth_at(fl, np.arange(*fl.span_s, 1 / 30))
    from estimate.truth_model import truth_from_table
    from hitme.tables import validate_truth

    truth = truth_from_table(validate_truth(truth_tab))
    t = truth_tab["t_s"].to_numpy()
    pos = truth_tab[["x_m", "y_m", "z_m"]].to_numpy()
    shift = 12345.678
    assert abs(coarse_offset(truth, t - shift, pos) - shift) < 0.02
    est = estimate_offset(truth, t - shift, pos)
    assert abs(est.offset_s - shift) < 1e-6 and est.coarse_s != 0.0
    assert replace(est, coarse_s=0.0).coarse_s == 0.0

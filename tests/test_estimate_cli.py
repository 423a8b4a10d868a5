"""The ``estimate truth`` command: outputs, formats, and bad input (one line, exit 2, nothing
written, no overwrite without --force)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from estimate.cli import cli
from hitme.cli import run
from hitme.schemas import BOUNCES_COLUMNS, TRUTH_COLUMNS

ROWS = [
    (1, 1, 0.0, 0.0, 0.0), (1, 2, 1.0, 2.0, 1.0), (1, 3, 1.8, 3.5, 1.5),
    (2, 1, 3.0, 1.0, 3.0), (2, 2, 3.7, 1.5, 2.0),
]


def write_bounces(path: Path, rows=ROWS, **cols) -> Path:
    df = pd.DataFrame(rows, columns=["throw", "bounce", "t_s", "x_m", "y_m"])
    df["sigma_t_s"], df["sigma_x_m"], df["sigma_y_m"] = 0.004, 0.01, 0.01
    df["frame"] = (df["t_s"] * 30).round().astype(int)
    df["confidence"], df["source"] = 0.9, "auto"
    for k, v in cols.items():
        df[k] = v
    df.to_csv(path, index=False)
    return path


def call(capsys, *args):
    code = run(cli, "estimate", [str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_truth_csv_at_a_fixed_rate(tmp_path, capsys):
    b = write_bounces(tmp_path / "bounces.csv")
    out = tmp_path / "truth.csv"
    code, stdout, err = call(capsys, "truth", b, "--rate", 100, "-o", out)
    assert code == 0, err
    t = pd.read_csv(out)
    assert list(t.columns[:len(TRUTH_COLUMNS)]) == list(TRUTH_COLUMNS)
    assert {"flight", "delta_v_bound_mps"} <= set(t.columns)
    assert len(t) == 181 + 71
    assert not t.isna().any().any()
    assert "252 samples in 3 flight(s) of 2 throw(s)" in stdout
    assert err == ""


def test_at_run_with_offset_json_and_monte_carlo(tmp_path, capsys):
    b = write_bounces(tmp_path / "bounces.csv")
    run_csv = tmp_path / "run.csv"
    pd.DataFrame({"t_s": np.arange(-0.5, 3.0, 1 / 30), "x_m": 0.0, "y_m": 0.0,
                  "z_m": 0.0}).to_csv(run_csv, index=False)
    out = tmp_path / "truth.csv"
    code, stdout, err = call(capsys, "truth", b, "--at", run_csv, "--time-offset", 0.5,
                             "--time-offset-sigma", 0.002, "--ball-diameter", 0.17,
                             "--check-mc", 500, "--json", "-o", out)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["model"]["terms"] == "eq10+centre"
    assert summary["model"]["centre_height_m"] == pytest.approx(0.085)
    assert summary["time_offset_s"] == 0.5
    assert len(summary["flights"]) == 3
    f0 = summary["flights"][0]
    for key in ("tau_s", "v0_mps", "sigma_v0_mps", "delta_v_bound_mps",
                "delta_v_bound_strict_mps", "eps_position_mps", "samples"):
        assert key in f0
    assert f0["tau_s"] == pytest.approx(1.0)
    assert summary["monte_carlo"]["draws"] == 500
    assert summary["monte_carlo"]["max_rel_sigma_diff"] < 0.25
    t = pd.read_csv(out)
    np.testing.assert_allclose(t["t_truth_s"], t["t_s"] + 0.5)
    assert summary["samples"] == len(t)
    assert summary["dropped_samples"] == summary["requested_samples"] - len(t)


def test_tum_format_is_readable_as_evo_reads_it(tmp_path, capsys):
    b = write_bounces(tmp_path / "bounces.csv")
    out = tmp_path / "truth.tum"
    code, _, err = call(capsys, "truth", b, "--format", "tum", "-o", out)
    assert code == 0, err
    # evo's file_interface.read_tum_trajectory_file: np.loadtxt, '#' comments, 8 columns.
    data = np.loadtxt(out, comments="#")
    assert data.shape[1] == 8
    np.testing.assert_array_equal(data[:, 4:], np.tile([0, 0, 0, 1], (len(data), 1)))
    assert (np.diff(data[:, 0]) > 0).all()
    assert out.read_text().startswith("# timestamp tx ty tz qx qy qz qw\n")


def test_drag_and_paper_bound_options(tmp_path, capsys):
    b = write_bounces(tmp_path / "bounces.csv")
    out = tmp_path / "truth.csv"
    code, stdout, err = call(capsys, "truth", b, "--drag", 0.02, "--cell", 0.1, "--dtau-s",
                             1 / 30, "--json", "-o", out)
    assert code == 0, err
    s = json.loads(stdout)
    assert s["model"]["terms"] == "eq10+centre+drag"  # the default ball: centre D/2 up
    assert s["flights"][0]["dx_m"] == pytest.approx(0.1)
    assert (pd.read_csv(out)["drag_per_m"] == 0.02).all()


def test_fit_drag_option(tmp_path, capsys):
    b = write_bounces(tmp_path / "bounces.csv")
    pts = tmp_path / "points.csv"
    # Points on the drag-free flights: the fitted k must come out near 0.
    code, _, _ = call(capsys, "truth", b, "--rate", 20, "-o", tmp_path / "free.csv")
    free = pd.read_csv(tmp_path / "free.csv")
    free[["t_s", "x_m", "y_m", "z_m"]].to_csv(pts, index=False)
    code, stdout, err = call(capsys, "truth", b, "--fit-drag", pts, "--json",
                             "-o", tmp_path / "truth.csv")
    assert code == 0, err
    fit = json.loads(stdout)["model"]["drag_fit"]
    assert fit["drag_per_m"] < 1e-6


def one_error_line(code, stdout, err):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("estimate")
    return lines[0]


BAD = {
    "nan": (dict(x_m=[0.0, np.nan, 3.5, 1.0, 1.5]), "x_m is empty or NaN"),
    "tau": (dict(t_s=[0.0, 1.0, 1.0, 3.0, 3.7]), "not positive"),
    "backwards": (dict(t_s=[0.0, 1.0, 0.8, 3.0, 3.7]), "not positive"),
    "mixed": (dict(t_s=[0.0, 1.0, 1.8, 1.5, 2.2]), "overlap in time"),
    "speed": (dict(x_m=[0.0, 2.0, 40.0, 1.0, 1.5]), "speed"),
    "ceiling": (dict(t_s=[0.0, 2.6, 3.0, 4.0, 4.6]), "ceiling"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_bounces_give_one_line_exit_2_and_write_nothing(tmp_path, capsys, name):
    cols, match = BAD[name]
    df = pd.DataFrame(ROWS, columns=["throw", "bounce", "t_s", "x_m", "y_m"])
    for k, v in cols.items():
        df[k] = v
    b = write_bounces(tmp_path / "bounces.csv", rows=df.itertuples(index=False))
    out = tmp_path / "truth.csv"
    line = one_error_line(*call(capsys, "truth", b, "-o", out))
    assert match in line and "bounces.csv" in line
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [b]


SHARED_BAD = "column sigma_t_shared_s must be in [0, sigma_t_s], got"


@pytest.mark.parametrize(("shared", "match"), [
    ([0.0, -0.001, 0.0, 0.0, 0.0], f"data row 2: {SHARED_BAD} -0.001"),
    ([0.0, 0.0, 0.005, 0.0, 0.0], f"data row 3: {SHARED_BAD} 0.005"),
    ([0.0, 0.0, 0.0, np.inf, 0.0], f"data row 4: {SHARED_BAD} inf"),
    ([0.0, "abc", 0.0, 0.0, 0.0], f"data row 2: {SHARED_BAD} nan"),
])
def test_a_bad_shared_time_sigma_is_refused_in_one_line(tmp_path, capsys, shared, match):
    # Text in the column ended in a traceback (float('abc')); an empty cell is a time that
    # nothing shares.
    b = write_bounces(tmp_path / "bounces.csv", sigma_t_shared_s=shared)
    out = tmp_path / "truth.csv"
    line = one_error_line(*call(capsys, "truth", b, "-o", out))
    assert match in line and "bounces.csv" in line
    assert list(tmp_path.iterdir()) == [b]
    ok = write_bounces(tmp_path / "ok.csv", sigma_t_shared_s=["", None, 0.001, "", ""])
    code, _, err = call(capsys, "truth", ok, "--rate", 100, "-o", out)
    assert code == 0, err


def test_text_in_a_correlation_column_is_refused_and_an_empty_cell_is_zero(tmp_path, capsys):
    # It was read as 0, like an empty cell, while the same text in sigma_t_shared_s is refused.
    b = write_bounces(tmp_path / "bounces.csv", corr_tx=[0.0, "abc", 0.0, 0.0, 0.0])
    line = one_error_line(*call(capsys, "truth", b, "-o", tmp_path / "truth.csv"))
    assert "data row 2: column corr_tx must be a correlation in [-1, 1], got nan" in line
    ok = write_bounces(tmp_path / "ok.csv", corr_tx=["", 0.1, None, "", ""])
    code, _, err = call(capsys, "truth", ok, "--rate", 100, "-o", tmp_path / "truth.csv")
    assert code == 0, err


def test_skip_bad_warns_and_writes_the_rest(tmp_path, capsys):
    df = pd.DataFrame(ROWS, columns=["throw", "bounce", "t_s", "x_m", "y_m"])
    df["x_m"] = [0.0, 2.0, 40.0, 1.0, 1.5]
    b = write_bounces(tmp_path / "bounces.csv", rows=df.itertuples(index=False))
    out = tmp_path / "truth.csv"
    code, stdout, err = call(capsys, "truth", b, "--skip-bad", "-o", out)
    assert code == 0
    assert err.count("warning") == 1 and "speed" in err
    assert sorted(pd.read_csv(out)["flight"].unique()) == [0, 1]


def test_missing_column_and_missing_file(tmp_path, capsys):
    b = tmp_path / "bounces.csv"
    pd.DataFrame({"throw": [1], "bounce": [1], "t_s": [0.0]}).to_csv(b, index=False)
    line = one_error_line(*call(capsys, "truth", b, "-o", tmp_path / "t.csv"))
    assert "missing column" in line and "x_m" in line
    line = one_error_line(*call(capsys, "truth", tmp_path / "nope.csv", "-o", tmp_path / "t.csv"))
    assert "no such file" in line
    assert not (tmp_path / "t.csv").exists()


def test_no_overwrite_without_force(tmp_path, capsys):
    b = write_bounces(tmp_path / "bounces.csv")
    out = tmp_path / "truth.csv"
    out.write_text("precious\n")
    line = one_error_line(*call(capsys, "truth", b, "-o", out))
    assert "--force" in line
    assert out.read_text() == "precious\n"
    code, _, err = call(capsys, "truth", b, "-o", out, "--force")
    assert code == 0, err
    assert out.read_text().startswith("throw,t_s")


@pytest.mark.parametrize("args, match", [
    (["--rate", "10", "--at", "run.csv"], "not both"),
    (["--time-offset", "0.1"], "--at"),
    (["--ball-diameter", "0.17", "--centre-height", "0.1"], "not both"),
    (["--rate", "-5"], "must be a finite number > 0"),
    (["--drag-sigma", "0.01"], "--drag-sigma needs --drag"),
    (["--format", "xml"], "xml"),
])
def test_bad_options_give_one_line(tmp_path, capsys, args, match):
    b = write_bounces(tmp_path / "bounces.csv")
    line = one_error_line(*call(capsys, "truth", b, "-o", tmp_path / "t.csv", *args))
    assert match in line
    assert not (tmp_path / "t.csv").exists()


def test_no_sample_inside_a_flight_is_an_error(tmp_path, capsys):
    b = write_bounces(tmp_path / "bounces.csv")
    run_csv = tmp_path / "run.csv"
    pd.DataFrame({"t_s": [100.0, 101.0]}).to_csv(run_csv, index=False)
    line = one_error_line(*call(capsys, "truth", b, "--at", run_csv, "-o", tmp_path / "t.csv"))
    assert "time-offset" in line
    assert not (tmp_path / "t.csv").exists()


def test_console_script_smoke(tmp_path):
    b = write_bounces(tmp_path / "bounces.csv")
    exe = Path(sys.executable).parent / "estimate"
    if not exe.exists():
        pytest.skip("console script not installed")
    bad = subprocess.run([str(exe), "truth", str(tmp_path / "nope.csv"), "-o",
                          str(tmp_path / "t.csv")], capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "Traceback" not in bad.stderr
    ok = subprocess.run([str(exe), "truth", str(b), "-o", str(tmp_path / "t.csv")],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert set(BOUNCES_COLUMNS) >= {"throw", "bounce"}

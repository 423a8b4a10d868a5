"""The report as a reviewer reads it: what page 1 says, which table holds what, one name per
metric, the frame stated once, a visible ±2σ band or none, labelled range bands."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from clitools import CliResult
from matplotlib.collections import PolyCollection

from hitme.cli import run as run_cli
from reports.cli import cli as report_cli
from reports.compare import CompareConfig, compare
from reports.metrics import METRICS, MIN_THROWS_FOR_CI, TRACKER_KEYS, TRUTH_KEYS
from reports.pdf import distribution_figures, title_figures, trajectory_figure
from reports.tables import render_table

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
CAMERA = SAMPLE / "webcam_camera.yaml"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """Two frame-P runs of the sample (3 cm and 6 cm noise) and its bounces with 1 cm, 4 ms σ."""
    from hitme.camerafile import load_camera

    d = tmp_path_factory.mktemp("presentation")
    pose = load_camera(CAMERA).robot_pose()
    web = pd.read_csv(SAMPLE / "truth_trajectory.csv").query("camera == 'webcam'")
    rng = np.random.default_rng(0)
    for name, noise in (("a", 0.03), ("b", 0.06)):
        p = pose.grid_to_paper(web[["x_m", "y_m", "z_m"]].to_numpy())
        p = p + rng.normal(0.0, noise, p.shape)
        pd.DataFrame({"t_s": web["t_s"].to_numpy(), "x_m": p[:, 0], "y_m": p[:, 1],
                      "z_m": p[:, 2]}).to_csv(d / f"{name}.csv", index=False)
    b = pd.read_csv(SAMPLE / "truth_bounces.csv")
    b.assign(sigma_x_m=0.01, sigma_y_m=0.01, sigma_t_s=0.004).to_csv(d / "bounces.csv", index=False)
    b.assign(sigma_x_m=1e-7, sigma_y_m=1e-7, sigma_t_s=1e-8).to_csv(d / "b_tiny.csv", index=False)
    return d


def _result(files, bounces="bounces.csv", runs=("a.csv", "b.csv"), **kw):
    from hitme.camerafile import load_camera

    return compare(CompareConfig(runs=tuple(files / r for r in runs), bounces=files / bounces,
                                 ball_diameter_m=0.17, camera_pose=load_camera(CAMERA).robot_pose(),
                                 **{"n_bootstrap": 100, **kw}))


def _texts(fig) -> list[str]:
    return [t.get_text() for t in fig.texts]


def _table_rows(ax) -> list[list[str]]:
    cells = ax.tables[0].get_celld()
    n_rows = max(r for r, _ in cells) + 1
    n_cols = max(c for _, c in cells) + 1
    return [[cells[r, c].get_text().get_text() for c in range(n_cols)] for r in range(n_rows)]


def test_page_one_warns_first_when_an_interval_rests_on_few_throws(files):
    res = _result(files)
    assert int(res.runs[0].metrics["n_throws"].value) == 3 < MIN_THROWS_FOR_CI
    assert len(res.ci_warnings) == 2 and all("3 throws (fewer than 5)" in w
                                             for w in res.ci_warnings)
    assert set(res.ci_warnings) <= set(res.warnings)
    page1 = _texts(title_figures(res)[0])
    first_input = page1.index("Inputs (SHA-256)")
    top = " ".join(t.lstrip("\u26a0 ") for t in page1[:first_input])
    assert "3 throws (fewer than 5)" in " ".join(top.split())
    assert not any("fewer than 5" in w for w in _result(files, n_bootstrap=0).warnings)


@pytest.fixture(scope="module")
def cli_run(files, tmp_path_factory):
    """One ``report compare`` on the console (a PDF costs seconds: rendered once); its
    stdout and stderr are captured by hand (a module fixture has no capsys)."""
    out = tmp_path_factory.mktemp("cli")
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = run_cli(report_cli, "report", [str(a) for a in (
            "compare", files / "a.csv", "--bounces", files / "bounces.csv", "--ball-diameter",
            "0.17", "--camera", CAMERA, "-o", out / "r.pdf", "--bootstrap", "50", "--json-out",
            out / "m.json")])
    res = CliResult(code, stdout.getvalue(), stderr.getvalue())
    assert res.code == 0, res.err
    return res, json.loads((out / "m.json").read_text())


def test_few_throws_warning_reaches_stderr_and_the_json(cli_run):
    res, doc = cli_run
    assert any("fewer than 5" in ln and ": warning:" in ln for ln in res.err.splitlines())
    assert any("fewer than 5" in w for w in doc["warnings"])


def test_page_one_tables_the_tracker_and_the_truth_apart(files):
    res = _result(files)
    fig = title_figures(res)[0]
    tables = [_table_rows(ax) for ax in fig.axes if ax.tables]
    tracker, truth = tables[0], tables[1]
    assert [r[0] for r in tracker] == ["metric", *TRACKER_KEYS, "n", "n_throws"]
    assert [r[0] for r in truth] == ["metric", *TRUTH_KEYS]
    # samples and throws are separate rows: 101 samples of 3 throws
    assert tracker[-2][2:] == ["101", "101"] and tracker[-1][2:] == ["3", "3"]
    # the truth's rows have no interval, the tracker's have one
    assert all("[" not in c for r in truth[1:] for c in r[2:])
    assert all("[" in c for r in tracker[1:5] for c in r[2:])
    titles = [t for f in title_figures(res) for t in _texts(f)]
    assert any(t.startswith("The truth's own error (not the tracker's") for t in titles)
    start = next(i for i, t in enumerate(titles) if t.startswith("The truth's own error at"))
    note = " ".join(titles[start:start + 4])
    assert "delta_v: the paper's eq. 12 for each flight" in note
    assert "covariances propagated to first order" in note
    # the truth's sigma: bounces of 1 cm give a centimetre-scale truth
    s = res.runs[0].metrics["truth_sigma_position"].value
    assert 0.005 < s < 0.05
    norm = np.sqrt((res.runs[0].associated.sigma_position_m ** 2).sum(axis=1))
    assert s == pytest.approx(float(np.median(norm)), rel=1e-12)
    assert res.runs[0].metrics["delta_v"].value == pytest.approx(
        float(np.mean(res.runs[0].associated.delta_v_mps)), rel=1e-12)


def test_paired_differences_are_of_the_tracker_only(files):
    res = _result(files)
    md = render_table(res, "markdown")
    assert "| a − b | position_error | m |" in md and "| a − b | delta_v |" not in md
    csv = render_table(res, "csv")
    table = pd.read_csv(io.StringIO(csv))
    assert set(table.query("group == 'paired difference'")["metric"]) == set(TRACKER_KEYS)
    truth_rows = table[table["metric"].isin(TRUTH_KEYS)]
    assert truth_rows["ci_low"].isna().all() and len(truth_rows) == 2 * len(TRUTH_KEYS)
    assert "delta_v" in res.to_json()["paired_differences"][0]  # kept for the JSON's readers


def test_one_name_per_metric_on_stdout_in_the_pdf_and_the_json(files, cli_run):
    res, doc = cli_run
    keys = {m.key for m in METRICS}
    stdout_names = [ln.split()[0] for ln in res.out.splitlines()[1:]
                    if ln and not ln.startswith(("the truth", "a:", "wrote"))]
    assert stdout_names == [*TRACKER_KEYS, "n", "n_throws", *TRUTH_KEYS]
    assert set(doc["runs"]["a"]["metrics"]) == keys
    pdf_names = {r[0] for ax in title_figures(_result(files, runs=("a.csv",)))[0].axes
                 if ax.tables for r in _table_rows(ax)[1:]}
    assert pdf_names <= keys


def test_the_frame_is_stated_once_and_right(files):
    fig = title_figures(_result(files))[0]
    texts = _texts(fig)
    assert sum("frame G" in t for t in texts) == 1
    assert "frame of the run files: P (moved into G, see Runs)" in texts
    assert not any(t.startswith("frame: ") for t in texts)


def _residual_bands(fig) -> list[bool]:
    right = [ax for ax in fig.axes if ax.get_ylabel().endswith("error (m)")]
    return [any(isinstance(c, PolyCollection) for c in ax.collections) for ax in right]


def test_the_2sigma_band_is_drawn_where_it_can_be_seen_and_named_otherwise(files):
    drawn = trajectory_figure(_result(files, runs=("a.csv",)).runs[0])
    assert _residual_bands(drawn) == [True, True, True]
    tiny = trajectory_figure(_result(files, "b_tiny.csv", runs=("a.csv",)).runs[0])
    assert _residual_bands(tiny) == [False, False, False]
    labels = [t.get_text() for ax in tiny.axes if ax.get_legend()
              for t in ax.get_legend().get_texts()]
    assert any("too thin to draw" in t for t in labels)
    # the position panels carry no band at all (a millimetre band on a metre axis)
    left = [ax for ax in drawn.axes if ax.get_ylabel().endswith("_G (m)")]
    assert len(left) == 3 and not any(ax.collections and any(
        isinstance(c, PolyCollection) for c in ax.collections) for ax in left)


def test_range_bands_are_shaded_and_labelled(files):
    fig = distribution_figures(_result(files, runs=("a.csv",)))[1]
    for ax in fig.axes:
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert {"near (< 1.5 m)", "medium (1.5–2.5 m)", "far (≥ 2.5 m)"} <= set(labels)
        assert {"near", "medium", "far"} <= {t.get_text() for t in ax.texts}

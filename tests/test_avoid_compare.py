"""`avoid compare` (Tables 1–3), `avoid decide`, Figure 3 and the CLI's error conventions."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from avoid.cli import cli
from avoid.compare import CompareConfig, format_tables, run_comparison
from avoid.decisions import decide_optimal, decide_parallelepiped
from avoid.errors import AvoidError, ParameterError
from avoid.plot import plot_decisions
from hitme.cli import run

SMALL = ["--trajectories", "400", "--seed", "3"]


def _run(argv, capsys):
    code = run(cli, "avoid", argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_comparison_rows_and_statistics_are_computed_from_the_decisions():
    res = run_comparison(CompareConfig(trajectories=500, seed=2, theta=0.4, repeats=1))
    assert [m.key for m in res.methods] == ["optimal_gradient_descent", "optimal_exact",
                                            "parallelepiped_R0.2", "parallelepiped_R0"]
    # Recompute one row independently from the drawn states.
    d = decide_parallelepiped(res.p0_m, res.v0_mps, 0.2)
    _, cp = decide_optimal(res.p0_m, res.v0_mps, 0.4)
    dot = np.einsum("ij,ij->i", d, cp.v_mps / np.linalg.norm(cp.v_mps, axis=1)[:, None])
    row = res.method("parallelepiped_R0.2")
    assert row.dot_mean == pytest.approx(dot.mean(), abs=1e-15)
    assert row.dot_var == pytest.approx(dot.var(), abs=1e-15)
    assert row.dot_median == pytest.approx(np.median(dot), abs=1e-15)
    assert res.method("optimal_exact").dot_mean == pytest.approx(math.sin(0.4), abs=1e-9)
    assert all(m.time_s > 0 for m in res.methods)
    assert 0 <= res.gd_other_minimum < 0.1
    assert res.boundary_fraction == 0.0  # throws toward the robot: interior closest points


def test_boundary_minima_are_counted_and_change_the_mean():
    from avoid.trajectories import ThrowDistribution

    # Aim points farther than some release points: some balls are closest right now.
    dist = ThrowDistribution(distance_m=(1.5, 1.6), aim_radius_m=1.4, aim_height_m=(1.0, 2.0))
    res = run_comparison(CompareConfig(trajectories=400, repeats=1, distribution=dist))
    assert 0 < res.boundary_fraction < 1
    assert abs(res.method("optimal_exact").dot_mean - math.sin(0.3)) > 1e-6


def test_comparison_is_reproducible_and_seed_dependent():
    a = run_comparison(CompareConfig(trajectories=200, seed=5, repeats=1))
    b = run_comparison(CompareConfig(trajectories=200, seed=5, repeats=1))
    c = run_comparison(CompareConfig(trajectories=200, seed=6, repeats=1))
    np.testing.assert_array_equal(a.p0_m, b.p0_m)
    assert a.method("parallelepiped_R0").dot_mean == b.method("parallelepiped_R0").dot_mean
    assert a.method("parallelepiped_R0").dot_mean != c.method("parallelepiped_R0").dot_mean


def test_baseline_subset():
    res = run_comparison(CompareConfig(trajectories=300, baseline_trajectories=50, repeats=1))
    assert res.method("optimal_gradient_descent").decisions == 50
    assert res.method("optimal_exact").decisions == 300


@pytest.mark.parametrize("kwargs", [{"trajectories": 0}, {"theta": 1.7}, {"reading": "x"},
                                    {"half_sizes_m": (-0.1,)}, {"baseline_trajectories": 0}])
def test_config_errors(kwargs):
    with pytest.raises(ParameterError):
        CompareConfig(**kwargs)


def test_tables_text_names_every_table_and_the_erratum():
    res = run_comparison(CompareConfig(trajectories=100, repeats=1))
    text = format_tables(res)
    for needle in ("Table 1", "Table 2", "Table 3", "0.1141", "0.3943", "0.1626", "sin θ",
                   "speed-up"):
        assert needle in text


def test_cli_compare_json_keys(capsys):
    code, out, err = _run(["compare", *SMALL, "--json"], capsys)
    assert code == 0, err
    payload = json.loads(out)
    assert set(payload["methods"]) == {"optimal_gradient_descent", "optimal_exact",
                                       "parallelepiped_R0.2", "parallelepiped_R0"}
    for row in payload["methods"].values():
        assert {"time_s", "dot_mean", "dot_var", "dot_median"} <= set(row)
    assert payload["methods"]["optimal_exact"]["dot_mean"] == pytest.approx(math.sin(0.3),
                                                                            abs=1e-9)


def test_cli_compare_text_and_plot(tmp_path, capsys):
    out_png = tmp_path / "fig3.png"
    code, out, err = _run(["compare", *SMALL, "-R", "0.3", "--reading", "first-contact",
                           "--plot", str(out_png)], capsys)
    assert code == 0, err
    assert "parallelepipedic R=0.3" in out and "first-contact" in out
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # An existing plot is not overwritten without --force, and nothing is computed.
    code, out, err = _run(["compare", *SMALL, "--plot", str(out_png)], capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    code, _, err = _run(["compare", *SMALL, "--plot", str(out_png), "--force"], capsys)
    assert code == 0, err


@pytest.mark.parametrize("argv, needle", [
    (["compare", "--theta-rad", "2"], "theta"),
    (["compare", "--theta-rad", "nan"], "theta"),
    (["compare", "--trajectories", "0"], "--trajectories"),
    (["compare", "--plot", "fig3.xyz"], "suffix"),
    (["compare", "-R", "-1"], "-R"),
    (["decide", "--position", "nan", "2", "1", "--velocity", "0", "-3", "1"], "not finite"),
    (["decide", "--position", "0", "2", "1", "--velocity", "0", "-3", "1", "--theta-rad", "-1"],
     "theta"),
    (["decide", "--position", "0", "2", "--velocity", "0", "-3", "1"], "error:"),
])
def test_cli_errors_are_one_line_and_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(argv, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert needle in err
    assert "Traceback" not in err
    assert not list(tmp_path.iterdir())  # no partial output


def test_cli_decide(capsys):
    argv = ["decide", "--position", "0", "2", "0.5", "--velocity", "0", "-5", "1.5", "--json"]
    code, out, err = _run(argv, capsys)
    assert code == 0, err
    payload = json.loads(out)
    assert payload["triggered"] is True
    d_opt, cp = decide_optimal([0, 2, 0.5], [0, -5, 1.5], 0.3)
    np.testing.assert_allclose(payload["optimal_direction"], d_opt[0])
    assert payload["closest_t_s"] == pytest.approx(cp.t_s[0])
    code, out, _ = _run(argv[:-1], capsys)
    assert code == 0 and "optimal direction" in out


def test_console_script_subprocess():
    proc = subprocess.run([sys.executable, "-c", "from avoid.cli import main; main()",
                           "compare", "--theta-rad", "3"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "avoid: error: theta must be in [0, pi/2] radians, got 3.0"]


def test_plot_draws_into_the_given_axes():
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    p0, v0 = [0.5, 2.0, 0.8], [-0.5, -4.0, 1.0]
    d_opt, _ = decide_optimal(p0, v0, 0.3)
    d_par = decide_parallelepiped(p0, v0, 0.2)
    plot_decisions(ax, p0, v0, d_opt[0], d_par[0], half_size_m=0.2, title="t")
    assert fig.axes == [ax]
    labels = [h.get_label() for h in ax.get_legend_handles_labels()[0]]
    assert {"trajectory", "closest point", "optimal", "parallelepipedic"} <= set(labels)


def test_avoid_error_is_a_hitme_error():
    from hitme.errors import HitmeError

    assert issubclass(AvoidError, HitmeError)

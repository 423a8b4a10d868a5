"""grid design / evaluate / validate: the paper's numbers, the errata, properties, CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grid.cli import cli
from grid.design import (
    CameraSpec,
    DesignInputs,
    design_camera_grid,
    design_grid,
    grid_terms,
    optimal_cells,
    optimal_size,
    rounded_grid,
    worst_case_bound,
)
from grid.validate import Noise, sample_velocity_errors, validate_bound
from hitme.ballistics import flight_velocity
from hitme.cli import run

FPS30 = DesignInputs(flight_time_s=1.0, timing_error_s=1 / 30)


def test_paper_optimum_at_30_fps():
    d = design_grid(FPS30)
    assert d.optimum.cells == pytest.approx(42.4264, abs=1e-4)
    assert d.optimum.size_m == pytest.approx(3.4684, abs=1e-4)
    assert d.optimum.cell_m == pytest.approx(0.08175, abs=1e-5)
    for eps in (d.optimum.eps_position_mps, d.optimum.eps_vertical_mps, d.optimum.eps_horizontal_mps):
        assert eps == pytest.approx(9.81 / 60, rel=1e-12)
    # Erratum 2: three equal terms add to 0.49 m/s, not the 0.32 printed.
    assert d.optimum.bound_mps == pytest.approx(0.4905, abs=1e-9)
    assert d.optimum.relative_error == pytest.approx(0.4905 / 3)


def test_paper_rounded_grid_is_4m_40_cells_and_matches_table4_delta_v():
    d = design_grid(FPS30)
    assert (d.rounded.size_m, d.rounded.cells) == (4.0, 40)
    # Table 4's Δv column lies between 0.488 and 0.606 m/s.
    assert d.rounded.bound_mps == pytest.approx(0.2 + 0.1635 + math.sqrt(2) * 4 / 30, rel=1e-12)
    assert round(d.rounded.bound_mps, 3) == 0.552
    assert 0.488 <= d.rounded.bound_mps <= 0.606


def test_erratum_1_planar_equal_vertical_would_halve_L():
    # The text's balance eps_planar = 2 eps_horizontal = eps_vertical gives g tau^2 / (4 sqrt 2).
    inputs = FPS30
    L_text = inputs.g * inputs.flight_time_s**2 / (4 * math.sqrt(2))
    assert L_text == pytest.approx(1.734, abs=1e-3)
    t = grid_terms(L_text, optimal_cells(inputs), inputs)
    assert t.eps_position_mps + t.eps_horizontal_mps == pytest.approx(t.eps_vertical_mps)
    # ...whereas eq. 15 is eps_horizontal = eps_vertical.
    t15 = grid_terms(optimal_size(inputs), optimal_cells(inputs), inputs)
    assert t15.eps_horizontal_mps == pytest.approx(t15.eps_vertical_mps)


def test_erratum_3_position_term_norm_is_2_sqrt2_dx_over_tau():
    # Worst case of (dx1 - dx0) / tau with each component of each bounce off by dx.
    dx, tau = 0.1, 1.0
    v = flight_velocity([0, 0, 0], [1, 1, 0], tau, 0.3)
    v_pert = flight_velocity([-dx, -dx, 0], [1 + dx, 1 + dx, 0], tau, 0.3)
    assert np.linalg.norm(v_pert - v) == pytest.approx(2 * math.sqrt(2) * dx / tau)


def test_timing_error_changes_the_optimum():
    sub = DesignInputs(timing_error_s=0.005)
    d = design_grid(sub)
    assert d.optimum.cells == pytest.approx(math.sqrt(2) / 0.005)
    assert d.optimum.size_m == pytest.approx(optimal_size(FPS30))  # eq. 15 has no Δτ
    assert d.optimum.bound_mps == pytest.approx(3 * 9.81 * 0.005 / 2)
    assert d.rounded.cells > 40


@settings(max_examples=60, deadline=None)
@given(
    tau=st.floats(0.5, 3.0),
    fps=st.floats(20.0, 1000.0),
    g=st.floats(1.0, 25.0),
    k=st.floats(0.25, 4.0),
)
def test_optimum_scales_as_eqs_14_15(tau, fps, g, k):
    a = DesignInputs(flight_time_s=tau, timing_error_s=1 / fps, g=g)
    b = DesignInputs(flight_time_s=tau * k, timing_error_s=1 / fps, g=g)
    assert optimal_cells(b) / optimal_cells(a) == pytest.approx(k, rel=1e-9)
    assert optimal_size(b) / optimal_size(a) == pytest.approx(k**2, rel=1e-9)
    c = DesignInputs(flight_time_s=tau, timing_error_s=1 / (fps * k), g=g)
    assert optimal_cells(c) / optimal_cells(a) == pytest.approx(k, rel=1e-9)
    t = grid_terms(optimal_size(a), optimal_cells(a), a)
    assert t.eps_position_mps == pytest.approx(t.eps_horizontal_mps, rel=1e-9)
    assert t.eps_horizontal_mps == pytest.approx(t.eps_vertical_mps, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    size=st.floats(0.5, 10.0),
    cells=st.integers(5, 400),
    fps=st.floats(15.0, 240.0),
    seed=st.integers(0, 2**31),
)
def test_strict_bound_dominates_every_sampled_error(size, cells, fps, seed):
    inputs = DesignInputs(timing_error_s=1 / fps)
    errors, own_bound, own_worst = sample_velocity_errors(
        size, size / cells, inputs, 2000, np.random.default_rng(seed), Noise.UNIFORM, 0.2
    )
    assert np.all(errors <= own_worst * (1 + 1e-12))
    # The paper's bound is first order and writes 2 dx / tau for a 2 sqrt(2) dx / tau norm:
    # it may be exceeded, but never by more than the strict bound's margin.
    assert np.all(errors <= own_bound * math.sqrt(2) / (1 - 1 / fps / 0.8) + 1e-12)


def test_validate_uniform_stays_inside_and_gaussian_exceeds():
    r = validate_bound(4.0, 40, FPS30, throws=200_000, seed=3)
    assert r.share_above_worst_case == 0.0
    assert r.max_mps < r.bound_worst_case_mps
    assert r.share_above_bound == 0.0  # corners of the box are rare: eq. 13 holds in practice
    assert 0.1 < r.p50_mps < r.p99_mps < r.bound_mps
    g = validate_bound(4.0, 40, FPS30, throws=200_000, noise=Noise.GAUSSIAN, seed=3)
    assert 0.005 < g.share_above_bound < 0.05  # 1σ reading: the bound is a ~99% interval
    assert g.p50_mps > r.p50_mps


def test_validate_is_seeded():
    a = validate_bound(4.0, 40, FPS30, throws=1000, seed=7)
    b = validate_bound(4.0, 40, FPS30, throws=1000, seed=7)
    assert np.array_equal(a.errors_mps, b.errors_mps)


def test_worst_case_bound_value():
    assert worst_case_bound(4.0, 0.1, FPS30) == pytest.approx(
        2 * math.sqrt(2) * 0.1 / (29 / 30) + 9.81 / 60 + math.sqrt(2) * 4 / 30 / (29 / 30)
    )


def test_rounding_rule():
    assert rounded_grid(3.468, 0.0817) == (4.0, 40)
    assert rounded_grid(2.0, 0.03) == (2.0, 80)  # 2.5 cm cells


def test_camera_model_gsd_and_balance():
    cam = CameraSpec(1920, 1080, 3.5, localisation_px=0.3, margin=0.05)
    d = design_camera_grid(FPS30, cam)
    t = d.optimum
    gsd = t.size_m * 1.1 / 1080
    assert d.camera["gsd_m"] == pytest.approx(gsd)
    assert t.position_error_m == pytest.approx(0.3 * gsd)
    assert t.eps_position_mps + t.eps_horizontal_mps == pytest.approx(t.eps_vertical_mps)
    # AprilTag rectification makes the position term negligible: the bound drops by ~1/3.
    assert t.bound_mps < 0.34
    assert d.camera["fov_deg"] == pytest.approx(
        math.degrees(2 * math.atan(t.size_m * 1.1 / 2 / 3.5))
    )


def test_camera_model_fixed_lens_caps_L_by_view():
    cam = CameraSpec(1920, 1080, 2.0, localisation_px=0.3, fov_deg=60)
    d = design_camera_grid(FPS30, cam)
    assert d.optimum.size_m <= 2 * 2.0 * math.tan(math.radians(30)) / 1.1 + 1e-12


# --- CLI ---------------------------------------------------------------------------------


def _run(args, capsys):
    code = run(cli, "grid", args)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_design_json_keys(capsys):
    code, out, err = _run(["design", "--fps", "30", "--json"], capsys)
    assert code == 0 and err == ""
    payload = json.loads(out)
    keys = {"cells", "size_m", "cell_m", "eps_position_mps", "eps_vertical_mps",
            "eps_horizontal_mps", "bound_mps", "relative_error"}
    assert keys <= payload.keys() and keys <= payload["rounded"].keys()
    assert payload["cells"] == pytest.approx(42.43, abs=0.005)
    assert payload["size_m"] == pytest.approx(3.468, abs=5e-4)
    assert payload["bound_mps"] == pytest.approx(0.49, abs=0.001)
    assert payload["rounded"]["size_m"] == 4 and payload["rounded"]["cells"] == 40


def test_cli_evaluate_paper_grid(capsys):
    code, out, _ = _run(["evaluate", "--size", "4", "--cells", "40", "--fps", "30", "--json"], capsys)
    assert code == 0
    assert json.loads(out)["bound_mps"] == pytest.approx(0.552, abs=5e-4)


def test_cli_evaluate_position_error(capsys):
    code, out, _ = _run(["evaluate", "--size", "4", "--cells", "40", "--fps", "30",
                         "--position-error", "0.005", "--json"], capsys)
    assert code == 0
    assert json.loads(out)["eps_position_mps"] == pytest.approx(0.01)


def test_cli_camera_design(capsys):
    code, out, _ = _run(["design", "--fps", "30", "--camera-resolution", "1920x1080",
                         "--camera-height", "3.5", "--json"], capsys)
    assert code == 0
    payload = json.loads(out)
    assert payload["model"] == "camera" and payload["camera"]["gsd_m"] > 0


def test_cli_validate_writes_plot_and_refuses_overwrite(tmp_path, capsys):
    png = tmp_path / "bound.png"
    args = ["validate", "--size", "4", "--cells", "40", "--fps", "30", "--throws", "5000",
            "--plot", str(png), "--json"]
    code, out, _ = _run(args, capsys)
    assert code == 0 and png.stat().st_size > 1000
    assert json.loads(out)["share_above_worst_case"] == 0.0
    before = png.read_bytes()
    code, out, err = _run(args, capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and str(png) in err
    assert png.read_bytes() == before


@pytest.mark.parametrize(
    "args, needle",
    [
        (["design", "--fps", "0"], "--fps"),
        (["design", "--fps", "-30"], "--fps"),
        (["design", "--fps", "abc"], "--fps"),
        (["design", "--fps", "nan"], "--fps"),
        (["design", "--fps", "30", "--flight-time-s", "-1"], "--flight-time-s"),
        (["design", "--fps", "30", "--unknown"], "--unknown"),
        (["design"], "--fps"),
        (["design", "--fps", "30", "--camera-resolution", "big", "--camera-height", "3"],
         "--camera-resolution"),
        (["design", "--fps", "30", "--camera-height", "3"], "--camera-resolution"),
        (["design", "--fps", "2", "--flight-time-s", "0.4"], "timing_error_s"),
        (["evaluate", "--size", "4", "--cells", "0", "--fps", "30"], "--cells"),
        (["evaluate", "--size", "x", "--cells", "40", "--fps", "30"], "--size"),
        (["validate", "--size", "4", "--cells", "40", "--fps", "30", "--noise", "laplace"],
         "--noise"),
    ],
)
def test_cli_bad_input_one_line_exit_2(args, needle, capsys):
    code, out, err = _run(args, capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert "Traceback" not in err


def test_console_script_exit_code_and_stderr():
    proc = subprocess.run([sys.executable, "-c", "from grid.cli import main; main()", "design",
                           "--fps", "0"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stdout == "" and len(proc.stderr.strip().splitlines()) == 1


def test_cli_warns_about_a_wide_angle_lens(capsys):
    code, out, err = _run(["design", "--fps", "30", "--camera-resolution", "640x480",
                           "--camera-height", "0.5", "--json"], capsys)
    assert code == 0 and json.loads(out)["camera"]["fov_deg"] > 100
    assert "warning" in err and "lens" in err and len(err.strip().splitlines()) == 1


def test_cli_validate_refuses_an_unknown_plot_suffix_before_working(tmp_path, capsys):
    code, out, err = _run(["validate", "--size", "4", "--cells", "40", "--fps", "30",
                           "--plot", str(tmp_path / "x.txt")], capsys)
    assert code == 2 and out == "" and "suffix" in err and not (tmp_path / "x.txt").exists()


def test_render_is_a_command_of_the_grid_script(tmp_path, capsys):
    out = tmp_path / "floor"
    out.mkdir()
    code, stdout, err = _run(["render", "--size", "1", "--cells", "10", "--tag-every", "5",
                              "--page", "a3", "-o", str(out), "--json"], capsys)
    assert code == 0, err
    assert {p.name for p in out.iterdir()} >= {"grid.json", "grid.pdf", "overview.png"}
    assert json.loads(stdout)

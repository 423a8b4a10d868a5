"""The benchmarks' footage check (benchmarks/clirun.py): a cached experiment whose camera file does not
state the readout is simulated again (its ``--camera`` runs would estimate the readout)."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"


def _benchmark_module(name: str):
    """A module of benchmarks/ (not a package: imported with the folder on sys.path)."""
    import importlib

    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(REPO / "benchmarks"))


@pytest.fixture(scope="module")
def clirun():
    return _benchmark_module("clirun")


def _experiment(tmp_path: Path, readout_line: bool) -> Path:
    d = tmp_path / "hd1"
    d.mkdir()
    shutil.copy(SAMPLE / "truth_bounces.csv", d)
    text = (SAMPLE / "overhead_camera.yaml").read_text()
    lines = [ln for ln in text.splitlines() if readout_line or "rolling_shutter" not in ln]
    (d / "overhead_camera.yaml").write_text("\n".join(lines) + "\n")
    return d


def test_footage_with_a_stated_readout_is_reused(clirun, tmp_path):
    assert clirun.footage_is_current(_experiment(tmp_path, readout_line=True))


def test_footage_whose_camera_file_has_no_readout_is_simulated_again(clirun, tmp_path):
    d = _experiment(tmp_path, readout_line=False)
    assert "rolling_shutter" not in (d / "overhead_camera.yaml").read_text()
    assert not clirun.footage_is_current(d)
    assert not clirun.footage_is_current(tmp_path / "missing")


def test_variant_toml_turns_the_light_and_sets_the_crf_in_the_overhead_table(clirun):
    import tomllib

    base = clirun.CHEAP_WEBCAM + "\n[overhead]\nreadout_s = 0.0\n"
    cfg = tomllib.loads(clirun.variant_toml(base, (0.4, 0.3, 1), 30))
    assert cfg["light_direction"] == [0.4, 0.3, 1.0]
    assert cfg["overhead"] == {"crf": 30, "readout_s": 0.0}
    assert cfg["webcam"]["width"] == 160
    assert tomllib.loads(clirun.variant_toml(clirun.CHEAP_WEBCAM, crf=10))["overhead"] == {"crf": 10}
    assert clirun.variant_toml(base) == base
    for bad in ("0.4,0.3", "0.4,north,1"):
        with pytest.raises(argparse.ArgumentTypeError, match="x,y,z"):
            clirun.parse_light(bad)


def test_footage_made_with_other_settings_is_simulated_again(clirun, tmp_path, monkeypatch):
    made = []
    monkeypatch.setattr(clirun.subprocess, "run", lambda cmd, **kw: made.append(cmd))
    d = _experiment(tmp_path, readout_line=True)
    assert clirun.ensure_experiment(d, "hd", 1) == d and not made
    clirun.ensure_experiment(d, "hd", 1, config_text="[overhead]\ncrf = 30\n")
    assert "--config" in made[-1]
    assert (tmp_path / "hd1.toml").read_text() == "[overhead]\ncrf = 30\n"
    assert not (tmp_path / "hd1.toml.new").exists()
    clirun.ensure_experiment(d, "hd", 1, config_text="[overhead]\ncrf = 30\n")
    assert len(made) == 1  # the same settings (footage stands in, the run is stubbed)
    clirun.ensure_experiment(d, "hd", 1)
    assert len(made) == 2 and "--config" not in made[-1]
    assert not (tmp_path / "hd1.toml").exists()


def test_a_failed_simulation_leaves_the_footages_settings_as_they_were(clirun, tmp_path,
                                                                      monkeypatch):
    """simulate replaces the folder only when it succeeds: the TOML must keep naming the
    footage that is there."""
    d = _experiment(tmp_path, readout_line=True)
    (tmp_path / "hd1.toml").write_text("[overhead]\ncrf = 10\n")

    def fail(cmd, **kw):
        raise clirun.subprocess.CalledProcessError(1, cmd)
    monkeypatch.setattr(clirun.subprocess, "run", fail)
    with pytest.raises(clirun.subprocess.CalledProcessError):
        clirun.ensure_experiment(d, "hd", 1, config_text="[overhead]\ncrf = 30\n")
    assert (tmp_path / "hd1.toml").read_text() == "[overhead]\ncrf = 10\n"
    with pytest.raises(clirun.subprocess.CalledProcessError):
        clirun.ensure_experiment(d, "hd", 1)
    assert (tmp_path / "hd1.toml").exists()


def test_variant_options_refuse_a_crf_outside_libx264s_range(clirun):
    ap = argparse.ArgumentParser()
    clirun.add_variant_options(ap)
    args = ap.parse_args(["--crf", "30", "--light", "0.4,0.3,1"])
    assert args.crf == 30 and args.light == (0.4, 0.3, 1.0)
    assert ap.parse_args([]).crf is None
    for bad in ("52", "-1", "23.5", "hard"):
        with pytest.raises(argparse.ArgumentTypeError, match="0-51"):
            clirun.parse_crf(bad)


def test_speed_times_every_side_in_one_rotation(monkeypatch):
    """bench_annotate.speed on the sample: the decode, the command, another tree's command
    and the command with other BLAS threads, each timed; every ratio to the decode out."""
    bench_annotate = _benchmark_module("bench_annotate")
    envs = []
    real = bench_annotate.timed
    monkeypatch.setattr(bench_annotate, "timed",
                        lambda cmd, env=None: envs.append(env) or real(cmd, env))
    out = bench_annotate.speed(SAMPLE, 1, against=REPO, blas_threads=2)
    assert {"ratio", "cpu_ratio", "against_ratio", "against_cpu_ratio", "blas_ratio",
            "blas_cpu_ratio"} <= out.keys()
    assert all(0 < out[k] < 100 for k in out if k.endswith("ratio"))
    assert envs[0] is None and envs[1] is None
    assert envs[2]["PYTHONPATH"] == str(REPO) and envs[3]["OPENBLAS_NUM_THREADS"] == "2"


def test_session_offsets_are_each_sessions_median_time_error():
    """The line the benchmarks print of what an estimated audio offset carries: each session's
    median time error, their mean and spread (ms)."""
    bench_annotate = _benchmark_module("bench_annotate")
    sessions = [np.array([[1e-3, 0, 0], [2e-3, 0, 0], [9e-3, 0, 0]]),
                np.array([[-1e-3, 0, 0], [0.0, 0, 0]]), np.zeros((0, 3))]
    line = bench_annotate.session_offsets(sessions)
    # medians 2.0 and -0.5 ms: mean +0.75, sd 1.77 over the 2 sessions with bounces
    assert "mean +0.75 ms, sd 1.77 ms over 2 sessions" in line
    assert "no bounces" in bench_annotate.session_offsets([np.zeros((0, 3))])


def test_session_calibration_is_each_sessions_median_error_over_its_median_sigma():
    """One z per session: its median time error over its bounces' median sigma of t (recovered
    from the errors and z-scores); the line counts the sessions within 2 sigma."""
    bench_annotate = _benchmark_module("bench_annotate")
    errors = [np.array([[1e-3, 0, 0], [2e-3, 0, 0], [9e-3, 0, 0]]),
              np.array([[-1e-3, 0, 0], [0.0, 0, 0]]), np.zeros((0, 3))]
    # sigmas 0.5, 1, 3 ms (median 1) and 0.25 ms (the zero error says nothing of its own)
    zs = [np.array([[2.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]]),
          np.array([[-4.0, 0, 0], [0.0, 0, 0]]), np.zeros((0, 3))]
    z = bench_annotate.session_calibration(errors, zs)
    np.testing.assert_allclose(z, [2.0, -2.0])
    line = bench_annotate.session_offsets(errors, zs)
    assert line.endswith("0 of 2 within 2 sigma, rms z 2.00")
    zs[0][:, 0] *= 2  # sigmas halved: the first session's draw is at 4 sigma
    np.testing.assert_allclose(bench_annotate.session_calibration(errors, zs), [4.0, -2.0])


@pytest.fixture(scope="module")
def detection_truth():
    return _benchmark_module("detection_truth")


def _throw_frames(c_uv, lit, move, saturated, n=30, throw=0, noise=None):
    """A throw's frame table (``detection_truth.frame_residuals``' columns) whose errors are
    the constant ``c_uv`` plus ``noise`` (n, 2): heights spread so the height pattern is
    fitted too."""
    import numpy as np
    import pandas as pd

    z = np.linspace(0.1, 1.2, n)
    e = np.asarray(c_uv, float) + (np.zeros((n, 2)) if noise is None else noise)
    return pd.DataFrame({"du": e[:, 0], "dv": e[:, 1],
                         "ratio": np.ones(n), "z": z, "throw": throw,
                         "lit_u": lit[0], "lit_v": lit[1], "move_u": move[0],
                         "move_v": move[1], "saturated": np.full(n, saturated)})


def test_lit_model_recovers_the_three_pulls(detection_truth):
    """Throws whose constant is L lit - g motion + k f lit (+ a little noise): lit_throws
    splits it along and across the lit side, lit_model's least squares gives L, g and k
    back, the trailing seen across the lit side too, and the scatter about a matching
    FitConfig is about the noise's (taken out: near 0)."""
    import numpy as np
    import pandas as pd

    from annotate.fitconfig import FitConfig

    rng = np.random.default_rng(3)
    L, g, k = 0.15, 0.14, 0.75
    seeds = []
    for s in range(6):
        throws = []
        for i in range(8):
            lit = np.array([np.cos(0.3 * s), np.sin(0.3 * s)])
            a = rng.uniform(-np.pi, np.pi)
            move = np.array([np.cos(a), np.sin(a)])
            f = rng.uniform(0.0, 0.6)
            c = (L + k * f) * lit - g * move + rng.normal(0.0, 0.01, 2)
            throws.append(_throw_frames(c, lit, move, f, throw=i,
                                        noise=rng.normal(0.0, 0.25, (30, 2))))
        seeds.append(pd.concat(throws, ignore_index=True))
    table = detection_truth.lit_throws(seeds)
    assert len(table) == 48
    m = detection_truth.lit_model(table, FitConfig(lit_bias_px=L, trail_bias_px=g,
                                                   saturation_bias_px=k))
    for key, want in (("L", L), ("g", g), ("k", k), ("g_across", g)):
        assert m[key] == pytest.approx(want, abs=0.04), key
    # The per-frame noise (0.25 px over 30 frames: 0.05 px on each throw's constant) is
    # taken out of the scatter; the throws' own 0.01 px is what is left.
    assert m["se_g"] < 0.02 and m["scatter"] < 0.03
    raw = table.along - (L - g * table.cos + k * table.saturated)
    assert np.sqrt(np.mean(raw**2)) > 0.04
    # Across the lit side only the trailing: its rms, the noise taken out.
    assert m["rms_across"] == pytest.approx(g * np.sqrt(np.mean(table.sin**2)), abs=0.015)
    assert m["rms_along"] == pytest.approx(np.sqrt(np.mean(table.along**2)), abs=0.02)
    # Against the old single size (no trailing, no clipping) the same throws scatter widely.
    assert detection_truth.lit_model(table, FitConfig(trail_bias_px=0.0,
                                                      saturation_bias_px=0.0))["scatter"] > 0.1
    assert f"g {m['g']:+.3f} ({m['se_g']:.3f})" in "\n".join(detection_truth.lit_lines(m))


def test_lit_tables_are_pooled_by_the_module(detection_truth, clirun, tmp_path, capsys):
    """--lit-table DIR writes DIR/<scene>[-light-..][-crfN].csv; detection_truth's main
    pools them and prints each table's model and the pooled one."""
    import numpy as np
    import pandas as pd

    ns = argparse.Namespace(light=(0.4, 0.3, 1.0), crf=30)
    assert clirun.lit_table_path(tmp_path, "hd", ns) == tmp_path / "hd-light-0.4-0.3-1-crf30.csv"
    assert clirun.lit_table_path(None, "hd", ns) is None
    assert clirun.lit_table_path(tmp_path, "phone", argparse.Namespace()) == tmp_path / "phone.csv"
    rng = np.random.default_rng(1)
    for name in ("a", "b"):
        cos, f = rng.uniform(-1, 1, 12), rng.uniform(0, 0.5, 12)
        pd.DataFrame({"along": 0.15 - 0.14 * cos + 0.75 * f, "across": 0.0,
                      "var_along": 1e-4, "var_across": 1e-4, "cos": cos,
                      "sin": np.sqrt(1 - cos**2), "saturated": f}).to_csv(tmp_path / f"{name}.csv",
                                                                            index=False)
    detection_truth.main([str(tmp_path / "a.csv"), str(tmp_path / "b.csv")])
    out = capsys.readouterr().out
    assert "pooled (2 tables)" in out and "24 throws" in out and "k +0.750" in out

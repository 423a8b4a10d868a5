"""The benchmarks' footage check (benchmarks/clirun.py): a cached experiment whose camera file does not
state the readout is simulated again (its ``--camera`` runs would estimate the readout)."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"


@pytest.fixture(scope="module")
def clirun():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import clirun
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    return clirun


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
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import bench_annotate
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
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

"""The benchmarks' footage check (benchmarks/clirun.py): a cached experiment whose camera file does not
state the readout is simulated again (its ``--camera`` runs would estimate the readout)."""

from __future__ import annotations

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

"""Shared test fixtures."""

from __future__ import annotations

import contextlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import settings

# A shared 2-core machine: never fail a property test on time (correctness is what they test).
settings.register_profile("hitme", deadline=None, print_blob=True)
settings.load_profile("hitme")

REPO = Path(__file__).resolve().parents[1]

# CI lays shared/ beside the checkout; HITME_REALDATA points elsewhere.
REALDATA = Path(os.environ.get("HITME_REALDATA", REPO.parent / "shared" / "realdata"))


@pytest.fixture(scope="session")
def realdata() -> Path:
    """The real images and footage of ../shared/realdata (never copied into the repo)."""
    if not REALDATA.is_dir():
        pytest.skip(f"real data not found at {REALDATA}")
    return REALDATA


SAMPLE = REPO / "data" / "sample"


@dataclass(frozen=True)
class AnnotatedSample:
    """One ``annotate bounces`` run of the committed sample, shared by the whole session.

    Attributes
    ----------
    bounces : Path
        Its ``bounces.csv`` (read-only: copy it before changing it).
    summary : dict
        Its ``--json`` summary.
    camera : Path
        The camera it solved (``--save-camera``).
    debug : Path
        Its ``--debug`` folder.
    """

    bounces: Path
    summary: dict
    camera: Path
    debug: Path


def _annotate_sample(folder: Path, with_camera: bool) -> AnnotatedSample:
    from annotate.cli import cli
    from hitme.cli import run

    out = AnnotatedSample(folder / "bounces.csv", {}, folder / "camera.yaml", folder / "debug")
    camera = ["--camera", str(SAMPLE / "overhead_camera.yaml")] if with_camera else []
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        rc = run(cli, "annotate", ["bounces", str(SAMPLE / "overhead.mp4"), "--grid",
                                   str(SAMPLE / "grid.json"), *camera, "-o", str(out.bounces),
                                   "--save-camera", str(out.camera), "--debug", str(out.debug),
                                   "--json"])
    assert rc == 0
    out.summary.update(json.loads(stdout.getvalue()))
    return out


@pytest.fixture(scope="session")
def annotated_sample(tmp_path_factory) -> AnnotatedSample:
    """The sample annotated with its camera file (the full annotation runs once a session)."""
    if not (SAMPLE / "overhead.mp4").exists():
        pytest.skip("no data/sample")
    return _annotate_sample(tmp_path_factory.mktemp("annotated_sample"), with_camera=True)


@pytest.fixture(scope="session")
def annotated_sample_self(tmp_path_factory) -> AnnotatedSample:
    """The sample annotated without a camera file (self-calibrated from the tags and flights)."""
    if not (SAMPLE / "overhead.mp4").exists():
        pytest.skip("no data/sample")
    return _annotate_sample(tmp_path_factory.mktemp("annotated_sample_self"), with_camera=False)


TINY_SCENE = """
[throws]
count = 1
bounces = 2
lead_in_s = 0.1
tail_s = 0.05

[overhead]
width = 160
height = 120
focal_px = 150.0

[webcam]
width = 160
height = 120
focal_px = 140.0
"""
"""The smallest scene worth simulating (one throw, two bounces, 160 x 120 cameras): a few
seconds of ``simulate experiment``."""


def simulate_tiny(folder: Path, scene_toml: str, *args: str) -> tuple[Path, Path]:
    """``simulate experiment`` of a scene given as TOML text, into ``folder/exp``.

    Returns the experiment folder and the TOML file (tests regenerate from it).
    """
    from hitme.cli import run
    from simulate.cli import cli

    toml = folder / "tiny.toml"
    toml.write_text(scene_toml)
    out = folder / "exp"
    assert run(cli, "simulate", ["experiment", "-o", str(out), "--config", str(toml),
                                 *args]) == 0
    return out, toml

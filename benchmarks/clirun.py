"""Helpers of the benchmarks: a hitme console script run in-process, a list of seeds, a
simulated experiment cached on disk."""

from __future__ import annotations

import contextlib
import importlib
import io
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def run_tool(module: str, argv: list) -> str:
    """Run the click group of ``module`` (``"annotate.cli"``) with ``argv`` (converted to
    text); return what it printed; end the benchmark with the command line if it failed."""
    from hitme.cli import run

    cli = importlib.import_module(module).cli
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = run(cli, module.split(".")[0], [str(a) for a in argv])
    if code != 0:
        sys.exit(f"{module} {' '.join(map(str, argv))} failed ({code})")
    return out.getvalue()


def parse_seeds(text: str) -> list[int]:
    """``"3"`` (seed 3), ``"3-7"`` (3 to 7), ``"1,4,9"`` or ``"1-3,8"``."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def footage_is_current(d: Path) -> bool:
    """Whether ``d`` holds a whole experiment whose camera file states the readout.

    Footage simulated before the camera files carried ``rolling_shutter_readout_s`` (0 for
    a global shutter) makes ``--camera`` runs estimate the readout from the audio instead of
    using the stated one: their bounce times move by up to 3 ms and their sigmas widen.
    """
    from hitme.camerafile import read_camera_file

    cam = d / "overhead_camera.yaml"
    if not ((d / "truth_bounces.csv").exists() and cam.exists()):
        return False
    return read_camera_file(cam).readout_s is not None


def ensure_experiment(d: Path, preset: str, seed: int, throws: int | None = None,
                      config_text: str | None = None) -> Path:
    """The experiment folder ``d`` (``simulate experiment --preset PRESET --seed SEED``, with
    ``--throws`` and a ``--config`` TOML of ``config_text`` when given), simulated on first
    use and again when it is not current (:func:`footage_is_current`)."""
    if footage_is_current(d):
        return d
    print(f"generating {preset} seed {seed} into {d} ...", file=sys.stderr, flush=True)
    d.parent.mkdir(parents=True, exist_ok=True)
    cmd = [str(BIN / "simulate"), "experiment", "--preset", preset, "--seed", str(seed),
           "-o", str(d), "--force"]
    if throws is not None:
        cmd += ["--throws", str(throws)]
    if config_text is not None:
        toml = d.parent / f"{d.name}.toml"
        toml.write_text(config_text)
        cmd += ["--config", str(toml)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return d


def scene_config(d: Path, preset: str, seed: int, throws: int | None = None):
    """The simulator's settings of the experiment folder ``d`` as :func:`ensure_experiment`
    made it: the preset, its ``--config`` TOML beside the folder if there is one, the seed
    and ``--throws``."""
    import dataclasses

    from simulate.config import load_config
    from simulate.presets import preset as preset_config

    cfg = preset_config(preset)
    toml = d.parent / f"{d.name}.toml"
    if toml.exists():
        cfg = load_config(toml, cfg)
    cfg = dataclasses.replace(cfg, seed=seed)
    if throws is not None:
        cfg = dataclasses.replace(cfg, throws=dataclasses.replace(cfg.throws, count=throws))
    return cfg

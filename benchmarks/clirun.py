"""Helpers of the benchmarks: a hitme console script run in-process, a list of seeds, a
simulated experiment cached on disk."""

from __future__ import annotations

import argparse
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


CHEAP_WEBCAM = """
[webcam]
width = 160
height = 120
focal_px = 140.0
noise_sigma = 0.0
shot_noise = 0.0
blur_samples = 1
supersample = 1
distractors = 0
clutter = 0
"""
"""Simulator settings that make the webcam (which annotate does not read) cheap to render."""


def variant_toml(base: str, light: tuple[float, float, float] | None = None,
                 crf: int | None = None) -> str:
    """The simulator TOML ``base`` (tables only) with the scene's light turned toward
    ``light`` (G, toward the light) and the overhead camera's H.264 CRF set to ``crf``: the
    benchmarks' ``--light`` and ``--crf``, footage beside the presets' to see how the
    detection biases follow the lights and the compression. ``base`` must not set ``crf``
    itself, and its overhead table, if any, is headed exactly ``[overhead]``."""
    text = base
    if crf is not None:
        if "[overhead]\n" in text:
            text = text.replace("[overhead]\n", f"[overhead]\ncrf = {int(crf)}\n", 1)
        else:
            text += f"\n[overhead]\ncrf = {int(crf)}\n"
    if light is not None:
        # A top-level key goes before the first table.
        text = f"light_direction = [{', '.join(str(float(c)) for c in light)}]\n" + text
    return text


def parse_crf(text: str) -> int:
    """``--crf``: an H.264 CRF, 0 (lossless) to 51 (libx264's range)."""
    try:
        crf = int(text)
    except ValueError:
        crf = -1
    if not 0 <= crf <= 51:
        raise argparse.ArgumentTypeError(f"--crf wants an integer 0-51, not {text!r}")
    return crf


def add_variant_options(ap: argparse.ArgumentParser) -> None:
    """``--light X,Y,Z`` and ``--crf N`` (:func:`variant_toml`), for the benchmarks that
    render the presets' scenes."""
    ap.add_argument("--light", type=parse_light, default=None, metavar="X,Y,Z",
                    help="turn the scene's light toward X,Y,Z (G; the presets': 0.3,-0.4,1); "
                    "use a --dir of its own")
    ap.add_argument("--crf", type=parse_crf, default=None,
                    help="the overhead camera's H.264 CRF (the presets': 23); a --dir of its own")


def add_lit_table_option(ap: argparse.ArgumentParser) -> None:
    """``--lit-table DIR``: with ``--residuals``, write each scene's per-throw pulls
    (``detection_truth.lit_throws``) to ``DIR/<scene>.csv``, which ``python
    benchmarks/detection_truth.py DIR/*.csv`` pools into the lit model's coefficients."""
    ap.add_argument("--lit-table", type=Path, default=None, metavar="DIR",
                    help="with --residuals, write the per-throw pulls to DIR/<scene>.csv")


def lit_table_path(directory: Path | None, scene: str, args: argparse.Namespace) -> Path | None:
    """``DIR/<scene>[-light-X-Y-Z][-crfN].csv`` for ``--lit-table DIR``, None without it."""
    if directory is None:
        return None
    name = scene
    if getattr(args, "light", None) is not None:
        name += "-light-" + "-".join(f"{c:g}" for c in args.light)
    if getattr(args, "crf", None) is not None:
        name += f"-crf{args.crf}"
    return directory / f"{name}.csv"


def parse_light(text: str) -> tuple[float, float, float]:
    """``"0.4,0.3,1"`` as the direction toward the light (x, y, z in G)."""
    try:
        parts = tuple(float(p) for p in text.split(","))
    except ValueError:
        parts = ()
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--light wants x,y,z, not {text!r}")
    return parts  # type: ignore[return-value]


def ensure_experiment(d: Path, preset: str, seed: int, throws: int | None = None,
                      config_text: str | None = None) -> Path:
    """The experiment folder ``d`` (``simulate experiment --preset PRESET --seed SEED``, with
    ``--throws`` and a ``--config`` TOML of ``config_text`` when given), simulated on first
    use and again when it is not current (:func:`footage_is_current`) or was simulated with
    other settings (the TOML beside it, ``D.toml``, says with which)."""
    toml = d.parent / f"{d.name}.toml"
    made_with = toml.read_text().strip() if toml.exists() else None
    wanted = config_text.strip() if config_text is not None else None
    if footage_is_current(d) and made_with == wanted:
        return d
    print(f"generating {preset} seed {seed} into {d} ...", file=sys.stderr, flush=True)
    d.parent.mkdir(parents=True, exist_ok=True)
    cmd = [str(BIN / "simulate"), "experiment", "--preset", preset, "--seed", str(seed),
           "-o", str(d), "--force"]
    if throws is not None:
        cmd += ["--throws", str(throws)]
    # The TOML beside the folder names the footage's settings only once simulate has
    # published it (it replaces a folder only when it succeeds).
    pending = d.parent / f"{d.name}.toml.new"
    if config_text is not None:
        pending.write_text(config_text)
        cmd += ["--config", str(pending)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    if config_text is not None:
        pending.replace(toml)
    else:
        toml.unlink(missing_ok=True)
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

"""``simulate``: the console script (thin: parse, build the configuration, one library call)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

from hitme.cli import PositiveFloat, PositiveInt, echo_json, main_exit, progress
from hitme.lens import LENS_MODELS
from simulate.config import PRESETS, load_config
from simulate.presets import preset


@click.group()
def cli() -> None:
    """Synthetic experiments with exact ground truth (overhead and webcam footage)."""


@cli.command()
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder to write the experiment into (created if missing).")
@click.option("--seed", type=PositiveInt(0), default=None, help="Random seed (default: the preset's, 1).")
@click.option("--throws", type=PositiveInt(1), default=None,
              help="Number of throws (default: the preset's).")
@click.option("--preset", "preset_name", type=click.Choice(PRESETS), default="small",
              show_default=True, help="Starting configuration.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="TOML file overriding preset values (see docs/simulate.md).")
@click.option("--hand-laid", is_flag=True,
              help="Lay the printed grid by hand: strips 2 mm off, turned 0.03 deg, stretched "
                   "0.1-0.3 % (the truth in grid_laid.json; grid.json stays nominal).")
@click.option("--force", is_flag=True, help="Replace existing output files.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def experiment(outdir: Path, seed: int | None, throws: int | None, preset_name: str,
               config_path: Path | None, hand_laid: bool, force: bool, as_json: bool) -> None:
    """Film a synthetic experiment and write its videos, cameras and exact truth into OUTDIR.

    Writes overhead.mp4, webcam.mp4, grid.json, overhead_camera.yaml, webcam_camera.yaml,
    truth_bounces.csv, truth_trajectory.csv, frames_overhead.csv, frames_webcam.csv and
    scene.json.

    Example:

        simulate experiment -o exp1 --preset small --seed 3 --throws 3
    """
    from simulate.experiment import run_experiment

    cfg = preset(preset_name)
    if config_path is not None:
        cfg = load_config(config_path, cfg)
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=seed)
    if throws is not None:
        cfg = dataclasses.replace(cfg, throws=dataclasses.replace(cfg.throws, count=throws))
    if hand_laid:
        from simulate.presets import HAND_LAID

        cfg = dataclasses.replace(cfg, laying=HAND_LAID)
    result = run_experiment(cfg, outdir, force=force, progress=progress)
    summary = {"outdir": str(result.outdir), "preset": cfg.preset, "seed": cfg.seed,
               "duration_s": round(result.duration_s, 3), "bounces": result.n_bounces,
               "frames": result.n_frames, "files": list(result.files)}
    if as_json:
        echo_json(summary)
    else:
        frames = ", ".join(f"{k} {v}" for k, v in result.n_frames.items())
        click.echo(f"wrote {len(result.files)} files to {result.outdir}: "
                   f"{result.duration_s:.2f} s, {result.n_bounces} bounces, frames: {frames}")


@cli.command()
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder to write the experiments (expNN/) and campaign.toml into.")
@click.option("--experiments", "n", required=True, type=PositiveInt(1),
              help="How many experiments.")
@click.option("--seed", type=PositiveInt(0), default=1, show_default=True,
              help="Experiment i (from 0) gets seed SEED + i.")
@click.option("--preset", "presets", default="small", show_default=True,
              help="Preset, or presets separated by commas (cycled over the experiments).")
@click.option("--throws", type=PositiveInt(1), default=None,
              help="Throws per experiment (default: the preset's).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="TOML file overriding preset values, for every experiment.")
@click.option("--trackers", default="paper,gravity", show_default=True,
              help="Trackers of the manifest, separated by commas: paper, gravity, gravity-rts.")
@click.option("--force", is_flag=True, help="Replace existing output files.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def campaign(outdir: Path, n: int, seed: int, presets: str, throws: int | None,
             config_path: Path | None, trackers: str, force: bool, as_json: bool) -> None:
    """Simulate N experiments (varied seeds, presets, ranges) and a ready campaign.toml.

    Experiment i has seed SEED + i and its range bands turned by i, so the first throws of
    successive experiments land near, medium and far in turn. Run the campaign with
    `campaign run OUTDIR/campaign.toml -o out/`.

    Example:

        simulate campaign -o sim --experiments 4 --preset small --throws 2
    """
    from simulate.campaign import write_campaign

    names = tuple(p.strip() for p in presets.split(",") if p.strip())
    for p in names:
        if p not in PRESETS:
            raise click.BadParameter(f"unknown preset {p!r} (choose from {', '.join(PRESETS)})",
                                     param_hint="--preset")
    result = write_campaign(outdir, n, seed=seed, presets=names, throws=throws,
                            config=config_path,
                            trackers=tuple(t.strip() for t in trackers.split(",") if t.strip()),
                            force=force, progress=progress)
    summary = {"manifest": str(result.manifest),
               "experiments": [{"name": nm, "outdir": str(r.outdir), "bounces": r.n_bounces,
                                "duration_s": round(r.duration_s, 3)}
                               for nm, r in result.experiments]}
    if as_json:
        echo_json(summary)
    else:
        click.echo(f"wrote {len(result.experiments)} experiment(s) and {result.manifest}; run "
                   f"`campaign run {result.manifest} -o OUT`")


@cli.command("calibration")
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder to write the footage into (created if missing).")
@click.option("--seed", type=PositiveInt(0), default=1, show_default=True, help="Random seed.")
@click.option("--views", type=PositiveInt(3), default=40, show_default=True,
              help="Board poses (one frame each; without --video-s).")
@click.option("--size", default="1280x720", show_default=True,
              help="Image WIDTHxHEIGHT of the random camera (not with --preset).")
@click.option("--lens", type=click.Choice(LENS_MODELS), default=None,
              help="The random camera's lens: pinhole (default), a 60-75 deg lab lens; fisheye, "
                   "a ~150 deg action camera's (not with --preset: the scene's lens is used).")
@click.option("--video-s", type=PositiveFloat(), default=None,
              help="Film a video this long instead: the board held by hand moving smoothly "
                   "through poses, blurred over the camera's exposure.")
@click.option("--preset", "preset_name", type=click.Choice(PRESETS), default=None,
              help="With --video-s: film through this scene's overhead camera (its lens, size, "
                   "frame rate, exposure, noise and compression) instead of a random one.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="TOML file overriding the preset's values (with --preset).")
@click.option("--force", is_flag=True, help="Replace existing output files.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def calibration(outdir: Path, seed: int, views: int, size: str, lens: str | None,
                video_s: float | None, preset_name: str | None, config_path: Path | None,
                force: bool,
                as_json: bool) -> None:
    """Film a ChArUco board held at many angles through a distorting lens.

    Writes board.mp4, camera_true.yaml (the exact camera) and poses.csv; the board is
    charuco:9x6:0.04:0.03 (see docs/calibration.md). Without --video-s each frame is one
    random pose of a random camera; with it, a continuous hand-held video (with --preset, of
    the overhead camera that `simulate experiment --preset` films with).

    Example:

        simulate calibration -o calib1 --seed 3
        simulate calibration -o calib2 --seed 3 --video-s 30 --preset hd
    """
    from simulate.calibration import plan_footage, write_footage

    try:
        width, height = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{size!r} is not WIDTHxHEIGHT", param_hint="--size") from None
    if width < 64 or height < 64:
        raise click.BadParameter("at least 64x64", param_hint="--size")
    if video_s is not None and video_s > 600:
        raise click.BadParameter("at most 600 s", param_hint="--video-s")
    if preset_name is None and config_path is not None:
        raise click.BadParameter("needs --preset", param_hint="--config")
    if preset_name is not None and video_s is None:
        raise click.BadParameter("needs --video-s", param_hint="--preset")
    if preset_name is not None and lens is not None:
        raise click.BadParameter("not with --preset (the scene's overhead lens is filmed "
                                 "through)", param_hint="--lens")
    lens = lens or "pinhole"
    footage = plan_footage(seed, width, height, views, lens=lens)
    if video_s is None:
        camera = footage.camera
        paths = write_footage(outdir, footage, force=force)
    else:
        camera, paths = _board_video(outdir, seed, footage.camera, video_s, preset_name,
                                     config_path, force)
    k = camera.camera_matrix
    what = f"{video_s:g} s video" if video_s is not None else f"{views} views"
    summary = {"outdir": str(outdir), "board": footage.board.text,
               "views": None if video_s is not None else views, "video_s": video_s,
               "lens": camera.model,
               "camera_matrix": k.tolist(), "distortion": camera.distortion.tolist(),
               "files": [str(p) for p in paths.values()]}
    if as_json:
        echo_json(summary)
    else:
        click.echo(f"{what} of {footage.board.text} through fx={k[0, 0]:.1f} "
                   f"cx={k[0, 2]:.1f} cy={k[1, 2]:.1f} k1={camera.distortion[0]:.3f}"
                   f" into {outdir}")


def _board_video(outdir: Path, seed: int, random_camera, video_s: float,
                 preset_name: str | None, config_path: Path | None, force: bool):
    """``simulate calibration --video-s``: the camera and the files written."""
    import numpy as np

    from hitme.outputs import Outputs
    from simulate.board_video import Filming, plan_path, scene_camera, write_board_video
    from simulate.calibration import DEFAULT_BOARD

    camera, filming = random_camera, Filming()
    if preset_name is not None:
        cfg = preset(preset_name)
        if config_path is not None:
            cfg = load_config(config_path, cfg)
        if cfg.overhead.readout_s > 0:
            raise click.BadParameter(
                f"the overhead camera of {preset_name} has a rolling shutter; the board video "
                "is filmed with a global shutter only", param_hint="--preset")
        camera, filming = scene_camera(cfg.overhead)
    path = plan_path(np.random.default_rng(seed), camera, DEFAULT_BOARD, video_s)
    with Outputs(force=force) as outputs:
        paths = write_board_video(outdir, camera, path, filming, outputs, seed)
    return camera, paths


def main() -> None:
    main_exit(cli, "simulate")

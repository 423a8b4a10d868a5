"""``simulate campaign``: N simulated experiments and a ready ``campaign.toml`` for them.

Experiment ``i`` (``exp01``, ``exp02``, ...) is the scene ``presets[i % len(presets)]`` with
seed ``seed + i``, and its range bands turned by ``i`` places, so that the first throws of
successive experiments land near, at medium range and far in turn: with few throws per
experiment the campaign still covers every band. The manifest (format: ``docs/campaign.md``)
lists every experiment's footage and camera files, and the trackers to run on its webcam.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hitme.outputs import Outputs
from simulate.config import SceneConfig, load_config
from simulate.errors import ConfigError
from simulate.experiment import ExperimentResult, declare_experiment, run_experiment
from simulate.presets import preset
from simulate.validation import validate

TRACKERS: dict[str, dict[str, object]] = {
    "paper": {},
    "gravity": {"filter": "gravity"},
    "gravity-rts": {"filter": "gravity", "smooth": True},
}
"""Named ``track run`` option sets the manifest can list (the paper's tracker, §5's filter)."""

MANIFEST = "campaign.toml"


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`write_campaign` wrote."""

    manifest: Path
    experiments: tuple[tuple[str, ExperimentResult], ...]


def experiment_name(i: int, n: int) -> str:
    """``exp01`` ... (zero-padded to the width of ``n``, at least two digits).

    Examples
    --------
    >>> experiment_name(0, 8), experiment_name(11, 120)
    ('exp01', 'exp012')
    """
    return f"exp{i + 1:0{max(2, len(str(n)))}d}"


def experiment_config(base: SceneConfig, i: int, seed: int) -> SceneConfig:
    """Scene ``i`` of a campaign: seed ``seed + i``, range bands turned by ``i``.

    Examples
    --------
    >>> from simulate.presets import preset
    >>> c = experiment_config(preset("small"), 1, 10)
    >>> c.seed, c.throws.ranges_m[0]
    (11, (1.5, 2.5))
    """
    r = base.throws.ranges_m
    k = i % len(r)
    throws = dataclasses.replace(base.throws, ranges_m=(*r[k:], *r[:k]))
    return dataclasses.replace(base, seed=seed + i, throws=throws)


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def manifest_text(names: list[str], diameters: list[float], trackers: tuple[str, ...]) -> str:
    """The ``campaign.toml`` of simulated experiments in folders ``names`` beside it."""
    out = ["# A campaign of simulated experiments (simulate campaign); see docs/campaign.md.",
           "# Paths are relative to this file.", "", "[defaults]"]
    for t in trackers:
        out += ["", f"[defaults.trackers.{t}]"]
        out += [f"{k} = {_toml_value(v)}" for k, v in TRACKERS[t].items()]
    for name, d in zip(names, diameters, strict=True):
        out += ["", "[[experiment]]", f'name = "{name}"',
                f'overhead_video = "{name}/overhead.mp4"', f'grid = "{name}/grid.json"',
                f'overhead_camera = "{name}/overhead_camera.yaml"',
                f'webcam_video = "{name}/webcam.mp4"',
                f'webcam_camera = "{name}/webcam_camera.yaml"', f"ball_diameter_m = {d!r}"]
    return "\n".join(out) + "\n"


def write_campaign(outdir: str | os.PathLike, n: int, *, seed: int = 1,
                   presets: tuple[str, ...] = ("small",), throws: int | None = None,
                   config: Path | None = None, trackers: tuple[str, ...] = ("paper", "gravity"),
                   force: bool = False, progress: Callable | None = None) -> CampaignResult:
    """Simulate ``n`` experiments into ``outdir/expNN/`` and write ``outdir/campaign.toml``.

    Parameters
    ----------
    outdir : path-like
    n : int
        How many experiments.
    seed : int
        Experiment ``i`` has seed ``seed + i``.
    presets : tuple of str
        Cycled over the experiments.
    throws : int, optional
        Throws per experiment (default: the preset's).
    config : Path, optional
        A scene TOML applied over every preset (``simulate experiment --config``).
    trackers : tuple of str
        Names from :data:`TRACKERS`.
    force : bool
        Replace existing files.

    Raises
    ------
    ConfigError, SceneError, OverwriteError, InputError
        Before anything is written (every scene is checked first).
    """
    if n < 1:
        raise ConfigError(f"--experiments must be >= 1, got {n}")
    for t in trackers:
        if t not in TRACKERS:
            raise ConfigError(f"unknown tracker {t!r} (choose from {', '.join(TRACKERS)})")
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise ConfigError("output path exists and is not a folder", str(out))
    with Outputs(force=force) as outputs:
        outputs.folder(out, "-o", names=(MANIFEST,))
        configs = []
        for i in range(n):
            base = preset(presets[i % len(presets)])
            if config is not None:
                base = load_config(config, base)
            if throws is not None:
                base = dataclasses.replace(base, throws=dataclasses.replace(base.throws,
                                                                            count=throws))
            name = experiment_name(i, n)
            configs.append((name, validate(experiment_config(base, i, seed))))
            declare_experiment(outputs, out / name)
        results = []
        for name, cfg in configs:
            results.append((name, run_experiment(cfg, out / name, progress=progress,
                                                 outputs=outputs)))
        text = manifest_text([nm for nm, _ in configs], [c.ball.diameter_m for _, c in configs],
                             trackers)
        outputs.write_text(out / MANIFEST, text)
    return CampaignResult(out / MANIFEST, tuple(results))


__all__ = ["MANIFEST", "TRACKERS", "CampaignResult", "experiment_config", "manifest_text",
           "write_campaign"]

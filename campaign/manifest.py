"""The campaign manifest (``campaign.toml``): what to run, read and validated before any work.

A manifest is a ``[defaults]`` table and one ``[[experiment]]`` table per experiment; every
experiment key may also be given in ``[defaults]`` (an experiment's own value wins, a table
such as ``trackers`` replaces the default one as a whole). Paths are relative to the
manifest's folder. The format, with an example, is in ``docs/campaign.md``.

Each stage's extra options are a TOML table of the stage's own command-line options (long
name without the dashes; ``true`` for a flag), checked against the console script's options
here, so a typo is a one-line error before anything runs. Options that the campaign sets
itself (inputs, outputs, ``--json``, ``--force``) and options that name a file (whose contents
would not be part of the cache key) are refused.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from campaign.errors import ManifestError
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M

EXPERIMENT_KEYS = frozenset({
    "name", "folder", "overhead_video", "grid", "overhead_camera", "webcam_camera",
    "ball_diameter_m", "webcam_video", "trackers", "runs", "decisions",
    "annotate", "review", "estimate", "report",
})
DEFAULT_KEYS = EXPERIMENT_KEYS - {"name", "folder"}
TOP_KEYS = frozenset({"defaults", "experiment"})
FILE_KEYS = ("overhead_video", "grid", "overhead_camera", "webcam_camera", "webcam_video",
             "decisions")
OPTION_TABLES = ("annotate", "review", "estimate", "report")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")

# Parameters each tool gets from the campaign itself (by click parameter name).
MANAGED: dict[str, frozenset[str]] = {
    "annotate": frozenset({"video", "grid_path", "camera_path", "ball_diameter", "output",
                           "as_json", "debug_dir", "save_camera", "force", "merge"}),
    "review": frozenset({"bounces_path", "video", "grid_path", "camera_path", "output", "sheet",
                         "decisions_path", "save_decisions", "only_flagged", "ball_diameter",
                         "force", "as_json"}),
    "estimate": frozenset({"bounces", "output", "at_run", "ball_diameter", "centre_height",
                           "fit_drag_points", "fmt", "as_json", "force"}),
    "track": frozenset({"video", "output", "camera_file", "ball_diameter_m", "as_json",
                        "force"}),
    "report": frozenset({"runs", "truth", "bounces", "camera_pose", "camera_file", "pdf",
                         "json_path", "tables", "preview", "force", "ball_diameter"}),
}
TOOL_NAMES = {"annotate": "annotate bounces", "review": "annotate review",
              "estimate": "estimate truth", "track": "track run", "report": "report compare"}


@dataclass(frozen=True)
class Tracker:
    """A named set of ``track run`` options (the command-line tokens, in manifest order)."""

    name: str
    args: tuple[str, ...]


@dataclass(frozen=True)
class Experiment:
    """One experiment of the campaign, every path absolute.

    Attributes
    ----------
    name : str
    folder : str
        Its output folder, relative to the campaign's output folder.
    overhead_video, grid, webcam_camera : Path
    overhead_camera : Path, optional
        Without it ``annotate bounces`` calibrates the camera from the tags.
    ball_diameter_m : float
    webcam_video : Path, optional
        Tracked by each of ``trackers``; or else ``runs`` gives existing ``run.csv`` files.
    trackers : tuple of Tracker
    runs : tuple of (str, Path)
        Existing tracker outputs, by tracker name.
    decisions : Path, optional
        A person's review decisions, applied with ``annotate review --decisions``.
    annotate_args, review_args, estimate_args, report_args : tuple of str
        Extra options of each stage.
    """

    name: str
    folder: str
    overhead_video: Path
    grid: Path
    webcam_camera: Path
    overhead_camera: Path | None = None
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M
    webcam_video: Path | None = None
    trackers: tuple[Tracker, ...] = ()
    runs: tuple[tuple[str, Path], ...] = ()
    decisions: Path | None = None
    annotate_args: tuple[str, ...] = ()
    review_args: tuple[str, ...] = ()
    estimate_args: tuple[str, ...] = ()
    report_args: tuple[str, ...] = ()

    @property
    def tracker_names(self) -> tuple[str, ...]:
        """The trackers scored in this experiment, in manifest order."""
        return tuple(t.name for t in self.trackers) if self.webcam_video is not None \
            else tuple(n for n, _ in self.runs)


@dataclass(frozen=True)
class Manifest:
    """A validated manifest: its path and its experiments, in manifest order."""

    path: Path
    experiments: tuple[Experiment, ...]


def _commands() -> dict[str, click.Command]:
    """The click commands whose options a manifest may set (imported only when needed)."""
    from annotate.cli import cli as annotate_cli
    from estimate.cli import cli as estimate_cli
    from reports.cli import cli as report_cli
    from track.cli import cli as track_cli

    return {"annotate": annotate_cli.commands["bounces"],
            "review": annotate_cli.commands["review"],
            "estimate": estimate_cli.commands["truth"], "track": track_cli.commands["run"],
            "report": report_cli.commands["compare"]}


def options_to_args(table: Any, stage: str, command: click.Command, where: str) -> tuple[str, ...]:
    """The command-line tokens of an option table, validated against ``command``.

    Parameters
    ----------
    table : dict
        ``{option: value}``; the option's long name without dashes (``-`` or ``_``).
    stage : str
        Which stage (for the options the campaign manages itself).
    command : click.Command
    where : str
        The table's key path, for error messages.

    Raises
    ------
    ManifestError
        An unknown or managed option, a file option, or a value the option refuses.
    """
    if not isinstance(table, dict):
        raise ManifestError("must be a table of options", where)
    by_opt = {o: p for p in command.params if isinstance(p, click.Option) for o in p.opts}
    args: list[str] = []
    for key, value in table.items():
        opt = "--" + str(key).replace("_", "-")
        param = by_opt.get(opt)
        if param is None:
            raise ManifestError(f"unknown option of `{TOOL_NAMES[stage]}`", f"{where}.{key}")
        if param.name in MANAGED[stage]:
            raise ManifestError("set by the campaign itself; not an option here", f"{where}.{key}")
        if isinstance(param.type, click.Path):
            raise ManifestError("names a file: not supported in a manifest (its contents "
                                "would not be part of the cache key)", f"{where}.{key}")
        values = value if isinstance(value, list) and param.multiple else [value]
        for v in values:
            if param.is_flag:
                if not isinstance(v, bool):
                    raise ManifestError("is a flag: give true or false", f"{where}.{key}")
                if v:
                    args.append(opt)
                continue
            if isinstance(v, bool) or not isinstance(v, str | int | float):
                raise ManifestError("must be a string or a number", f"{where}.{key}")
            try:
                param.type.convert(v, param, None)
            except click.BadParameter as exc:
                raise ManifestError(" ".join(exc.format_message().split()),
                                    f"{where}.{key}") from None
            args += [opt, _token(v)]
    return tuple(args)


def _token(v: str | int | float) -> str:
    """A manifest value as the command-line token a person would type."""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)


def _file(base: Path, value: Any, where: str) -> Path:
    if not isinstance(value, str) or not value:
        raise ManifestError("must be a path (a string)", where)
    p = (base / value).resolve()
    if not p.is_file():
        raise ManifestError(f"no such file: {p}", where)
    return p


def _experiment(raw: Any, index: int, defaults: dict, base: Path,
                commands: dict[str, click.Command]) -> Experiment:
    where0 = f"experiment[{index}]"
    if not isinstance(raw, dict):
        raise ManifestError("must be a table ([[experiment]])", where0)
    name = raw.get("name")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ManifestError("needs a name of letters, digits, '.', '_' or '-' (it names "
                            "the experiment's folder)", f"{where0}.name")
    where = f"experiment.{name}"
    for key in raw:
        if key not in EXPERIMENT_KEYS:
            raise ManifestError("unknown key", f"{where}.{key}")
    e = {**defaults, **raw}
    folder = e.get("folder", name)
    if not isinstance(folder, str) or not folder or Path(folder).is_absolute() or \
            ".." in Path(folder).parts:
        raise ManifestError("must be a folder relative to the output folder, without '..'",
                            f"{where}.folder")
    for key in ("overhead_video", "grid", "webcam_camera"):
        if key not in e:
            raise ManifestError("missing (required)", f"{where}.{key}")
    files = {k: _file(base, e[k], f"{where}.{k}") for k in FILE_KEYS if k in e}
    d = e.get("ball_diameter_m", DEFAULT_BALL_DIAMETER_M)
    if isinstance(d, bool) or not isinstance(d, int | float) or not (math.isfinite(d) and d > 0):
        raise ManifestError("must be a number > 0 (metres)", f"{where}.ball_diameter_m")
    has_video, has_runs = "webcam_video" in e, "runs" in e
    if has_video == has_runs:
        raise ManifestError("give either webcam_video (with trackers) or runs (existing "
                            "run.csv files)", f"{where}.webcam_video")
    trackers, runs = _trackers_or_runs(e, raw, has_video, where, base, commands)
    if "decisions" not in e and "review" in raw:
        raise ManifestError("review options need decisions (a decisions CSV)", f"{where}.review")
    stage_args = {s: options_to_args(e.get(s, {}), s, commands[s], f"{where}.{s}")
                  for s in OPTION_TABLES}
    return Experiment(
        name=name, folder=folder, overhead_video=files["overhead_video"], grid=files["grid"],
        webcam_camera=files["webcam_camera"], overhead_camera=files.get("overhead_camera"),
        ball_diameter_m=float(d), webcam_video=files.get("webcam_video"), trackers=trackers,
        runs=runs, decisions=files.get("decisions"), annotate_args=stage_args["annotate"],
        review_args=stage_args["review"], estimate_args=stage_args["estimate"],
        report_args=stage_args["report"],
    )


def _trackers_or_runs(e: dict, raw: dict, has_video: bool, where: str, base: Path,
                      commands: dict[str, click.Command],
                      ) -> tuple[tuple[Tracker, ...], tuple[tuple[str, Path], ...]]:
    """The experiment's named trackers (with a webcam video) or its existing runs."""
    if has_video:
        table = e.get("trackers", {"paper": {}})
        if not isinstance(table, dict) or not table:
            raise ManifestError("must be a table of named trackers", f"{where}.trackers")
        return tuple(
            Tracker(_tracker_name(t, f"{where}.trackers.{t}"),
                    options_to_args(opts, "track", commands["track"], f"{where}.trackers.{t}"))
            for t, opts in table.items()), ()
    if "trackers" in raw:
        raise ManifestError("trackers need a webcam_video; with runs there is nothing to "
                            "track", f"{where}.trackers")
    table = e["runs"]
    if not isinstance(table, dict) or not table:
        raise ManifestError("must be a table {tracker = \"run.csv\"}", f"{where}.runs")
    return (), tuple((_tracker_name(t, f"{where}.runs.{t}"),
                      _file(base, p, f"{where}.runs.{t}")) for t, p in table.items())


def _tracker_name(name: str, where: str) -> str:
    if not NAME_RE.match(name):
        raise ManifestError("a tracker's name is letters, digits, '.', '_' or '-' (it names "
                            "its run_NAME.csv)", where)
    return name


def parse_manifest(table: dict, path: Path) -> Manifest:
    """Validate a decoded manifest (``tomllib`` output); paths relative to ``path``'s folder.

    Raises
    ------
    ManifestError
        One problem, naming its key.
    """
    base = path.resolve().parent
    for key in table:
        if key not in TOP_KEYS:
            raise ManifestError("unknown key (expected [defaults] and [[experiment]])", key)
    defaults = table.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ManifestError("must be a table", "defaults")
    for key in defaults:
        if key not in DEFAULT_KEYS:
            raise ManifestError("unknown key", f"defaults.{key}")
    raw = table.get("experiment")
    if not isinstance(raw, list) or not raw:
        raise ManifestError("no experiment: add [[experiment]] tables", "experiment")
    commands = _commands()
    experiments = [_experiment(r, i, defaults, base, commands) for i, r in enumerate(raw)]
    seen: dict[str, str] = {}
    folders: dict[str, str] = {}
    videos: dict[Path, str] = {}
    for e in experiments:
        if e.name in seen:
            raise ManifestError("listed twice", f"experiment.{e.name}")
        seen[e.name] = e.name
        folder = str(Path(e.folder))
        if folder in folders:
            raise ManifestError(f"writes the folder {folder!r} that experiment "
                                f"{folders[folder]!r} writes", f"experiment.{e.name}.folder")
        folders[folder] = e.name
        # The same footage twice would count its throws twice in the pooled intervals.
        if e.overhead_video in videos:
            raise ManifestError(f"listed twice: the same overhead video as experiment "
                                f"{videos[e.overhead_video]!r}",
                                f"experiment.{e.name}.overhead_video")
        videos[e.overhead_video] = e.name
    return Manifest(path.resolve(), tuple(experiments))


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate ``campaign.toml``.

    Raises
    ------
    ManifestError
        The file is missing, not TOML, or has a bad key (one line naming it).
    """
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as exc:
        raise ManifestError(f"cannot read the manifest ({exc.strerror})", str(p)) from None
    try:
        table = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"not a valid TOML file ({exc})", str(p)) from None
    try:
        return parse_manifest(table, p)
    except ManifestError as exc:
        raise ManifestError(exc.message, f"{p}: {exc.source}" if exc.source else str(p)) from None


__all__ = ["Experiment", "Manifest", "Tracker", "load_manifest", "options_to_args",
           "parse_manifest"]

"""A whole synthetic experiment: plan, simulate, render, write (``simulate experiment``).

:func:`run_experiment` validates everything first (configuration, grid, throws, what each
camera sees), then renders both videos and writes every file through temporary files that are
renamed into place only when all of them are complete: bad input leaves no partial output.
The file formats are in ``docs/simulate.md``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hitme.camera import CameraModel, RobotPose
from hitme.camerafile import save_camera
from hitme.errors import InputError
from hitme.gridfile import GridSpec, save_grid
from hitme.gridlayout import layout_grid
from hitme.outputs import Outputs
from hitme.schemas import BOUNCES_COLUMNS
from hitme.video import TIME_BASE, VideoWriter
from simulate.audio import impact_track
from simulate.cameras import (
    check_sees_grid,
    in_image,
    overhead_camera,
    robot_pose,
    webcam_camera,
)
from simulate.config import CameraConfig, SceneConfig, to_dict
from simulate.errors import ConfigError, SceneError
from simulate.frame import ball_look, render_frame_float
from simulate.laying import LaidGrid, lay_grid
from simulate.physics import Motion, simulate_motion
from simulate.render import View, add_noise
from simulate.shutter import ExposurePlan, Light, exposure_plan, frame_light_gain, light_of
from simulate.validation import validate
from simulate.video import FrameTimes, frame_times

CAMERAS = ("overhead", "webcam")
FILES = (
    "overhead.mp4", "webcam.mp4", "grid.json", "overhead_camera.yaml", "webcam_camera.yaml",
    "truth_bounces.csv", "truth_trajectory.csv", "frames_overhead.csv", "frames_webcam.csv",
    "scene.json",
)
TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "throw",
                      "camera", "frame", "t_camera_s", "phase")
LAID_FILE = "grid_laid.json"
"""Where a grid laid by hand really lies (written only when the laying is imperfect)."""
FORMAT = "hitme.simulate.scene"
VERSION = 1


@dataclass(frozen=True)
class Scene:
    """Everything decided before rendering: the physics, the cameras, their frame times."""

    config: SceneConfig
    grid: GridSpec
    motion: Motion
    cameras: dict[str, CameraModel]
    frames: dict[str, FrameTimes]
    pose: RobotPose
    light: dict[str, Light]
    exposure: dict[str, ExposurePlan]
    laid: LaidGrid | None = None
    """The grid as laid by hand (None: exactly where grid.json says)."""

    @property
    def floor_grid(self) -> GridSpec:
        """The grid the footage shows: as laid, or the nominal one."""
        return self.laid.laid if self.laid is not None else self.grid

    @property
    def files(self) -> tuple[str, ...]:
        """The files this experiment writes (``grid_laid.json`` when the grid is laid)."""
        return FILES + ((LAID_FILE,) if self.laid is not None else ())


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`run_experiment` wrote."""

    outdir: Path
    files: tuple[str, ...]
    n_frames: dict[str, int]
    n_bounces: int
    duration_s: float


def build_grid(cfg: SceneConfig) -> GridSpec:
    """The grid of the scene, laid out by :func:`hitme.gridlayout.layout_grid`."""
    g = cfg.grid
    try:
        return layout_grid(g.size_m, g.cells, g.tag_size_m, g.tag_every, g.family)
    except ValueError as exc:
        raise ConfigError(f"grid: {exc}") from None


def _camera_cfg(cfg: SceneConfig, name: str) -> CameraConfig:
    return cfg.overhead if name == "overhead" else cfg.webcam


def plan_scene(cfg: SceneConfig) -> Scene:
    """Validate the configuration and decide the scene; no rendering, no files.

    Raises
    ------
    ConfigError, SceneError
        Bad values; a camera that cannot see the grid; a throw that never lands or bounces
        where the overhead camera cannot see it.
    """
    validate(cfg)
    grid = build_grid(cfg)
    motion = simulate_motion(cfg)
    cams = {"overhead": overhead_camera(cfg.overhead), "webcam": webcam_camera(cfg)}
    _, corners = grid.tag_corners_m()
    check_sees_grid(cams["overhead"], corners, "overhead")
    # The overhead camera must see every bounce (the ball at contact, whole).
    r = cfg.ball.diameter_m / 2
    for b in motion.bounces():
        centre = b.contact_m + [0.0, 0.0, r]
        ring = centre + r * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0.0]])
        if not in_image(cams["overhead"], ring).all():
            raise SceneError(f"throw {b.throw} bounce {b.bounce} at ({b.contact_m[0]:.2f}, "
                             f"{b.contact_m[1]:.2f}) m is outside the overhead camera's view")
    frames, light, exposure = {}, {}, {}
    for k, name in enumerate(CAMERAS):
        ccfg = _camera_cfg(cfg, name)
        if motion.duration_s + ccfg.clock_offset_s <= 0:
            raise ConfigError(f"{name}.clock_offset_s is so negative the camera records nothing")
        rng = np.random.default_rng([cfg.seed, 10 + k])
        frames[name] = frame_times(ccfg, motion.duration_s, rng)
        # Own streams: scenes without flicker or auto exposure keep their old draws.
        light[name] = light_of(ccfg, np.random.default_rng([cfg.seed, 40 + k]))
        exposure[name] = exposure_plan(ccfg, len(frames[name].pts),
                                       np.random.default_rng([cfg.seed, 50 + k]))
    laid = None if cfg.laying.perfect else lay_grid(grid, cfg.laying,
                                                    np.random.default_rng([cfg.seed, 60]))
    return Scene(cfg, grid, motion, cams, frames, robot_pose(cfg), light, exposure, laid)


# --- truth tables --------------------------------------------------------------------------


def truth_bounces(scene: Scene) -> pd.DataFrame:
    """``truth_bounces.csv``: the exact bounces in the ``bounces.csv`` columns."""
    ft = scene.frames["overhead"]
    t_frames = ft.t_true_s
    rows = []
    for b in scene.motion.bounces():
        frame = int(np.argmin(np.abs(t_frames - b.t_s)))
        vi, vo = b.velocity_in_mps, b.velocity_out_mps
        rows.append({
            "throw": b.throw, "bounce": b.bounce, "t_s": b.t_s,
            "x_m": b.contact_m[0], "y_m": b.contact_m[1],
            "sigma_t_s": 0.0, "sigma_x_m": 0.0, "sigma_y_m": 0.0,
            "frame": frame, "confidence": 1.0, "source": "auto",
            "vx_in_mps": vi[0], "vy_in_mps": vi[1], "vz_in_mps": vi[2],
            "vx_out_mps": vo[0], "vy_out_mps": vo[1], "vz_out_mps": vo[2],
            "impact_speed_mps": float(np.linalg.norm(vi)),
        })
    table = pd.DataFrame(rows)
    return table[list(BOUNCES_COLUMNS) + [c for c in table.columns if c not in BOUNCES_COLUMNS]]


def truth_trajectory(scene: Scene) -> pd.DataFrame:
    """``truth_trajectory.csv``: the centre's state at every frame (with a ball) of each camera."""
    parts = []
    for name in CAMERAS:
        ft = scene.frames[name]
        t = ft.t_true_s
        p, v, which = scene.motion.state(t)
        present = which > 0
        held = np.zeros(len(t), dtype=bool)
        for th in scene.motion.throws:
            held |= (t >= th.hold_start_s) & (t < th.release_s)
        parts.append(pd.DataFrame({
            "t_s": t[present], "x_m": p[present, 0], "y_m": p[present, 1],
            "z_m": p[present, 2], "vx_mps": v[present, 0], "vy_mps": v[present, 1],
            "vz_mps": v[present, 2], "throw": which[present], "camera": name,
            "frame": np.flatnonzero(present), "t_camera_s": ft.t_camera_s[present],
            "phase": np.where(held[present], "held", "flight"),
        }))
    return pd.concat(parts, ignore_index=True)[list(TRAJECTORY_COLUMNS)]


def frames_table(ft: FrameTimes, plan: ExposurePlan) -> pd.DataFrame:
    """``frames_<camera>.csv``."""
    return pd.DataFrame({"frame": np.arange(len(ft.pts)), "t_s": ft.t_camera_s,
                         "t_true_s": ft.t_true_s, "nominal_index": ft.nominal_index,
                         "pts": ft.pts, "exposure_s": plan.exposure_s, "gain": plan.gain})


# --- rendering -----------------------------------------------------------------------------


def build_view(scene: Scene, name: str) -> View:
    """The static view of one camera (floor and room rendered once)."""
    from simulate.overhead import overhead_view
    from simulate.webcam import webcam_view

    cfg = scene.config
    if name == "overhead":
        return overhead_view(scene.cameras[name], cfg.overhead, scene.floor_grid,
                             cfg.grid.texture_px_per_m)
    return webcam_view(scene.cameras[name], cfg, scene.floor_grid)


def render_video(scene: Scene, name: str, path: Path,
                 progress: Callable | None = None) -> None:
    """Render every frame of one camera and encode it to ``path``."""
    cfg = scene.config
    cam = _camera_cfg(cfg, name)
    view = build_view(scene, name)
    look = ball_look(cfg, cam)
    ft = scene.frames[name]
    rng = np.random.default_rng([cfg.seed, 20 + CAMERAS.index(name)])
    audio = None
    if cfg.audio.enabled:
        mic = scene.cameras[name].centre_g()
        duration = float(ft.t_camera_s[-1]) + 1.0 / cam.fps
        audio = impact_track(scene.motion.bounces(), mic, cfg.audio, cam.clock_offset_s,
                             duration, np.random.default_rng([cfg.seed, 30 + CAMERAS.index(name)]))
    light, plan = scene.light[name], scene.exposure[name]
    frames = enumerate(zip(ft.pts, ft.t_true_s, strict=True))
    if progress is not None:
        frames = progress(frames, len(ft.pts), name)
    with VideoWriter(path, cam.width, cam.height, cam.fps, cam.crf, cam.encoder_preset,
                     audio, cfg.audio.sample_rate_hz) as writer:
        for k, (pts, t) in frames:
            exposure = float(plan.exposure_s[k])
            img = render_frame_float(view, scene.motion, float(t), look, cam, cfg.throws.hand,
                                     exposure)
            gain = frame_light_gain(light, plan, k, float(t), cam.readout_s, cam.height)
            if gain is not None:
                img = img * gain[:, None, None]
            writer.write(add_noise(img, cam, rng), int(pts))


# --- scene.json ----------------------------------------------------------------------------


def scene_document(scene: Scene) -> dict[str, Any]:
    """The ``scene.json`` document (keys in ``docs/simulate.md``)."""
    from hitme import __version__

    cfg = scene.config
    pose = scene.pose
    cameras = {}
    for name in CAMERAS:
        ccfg = _camera_cfg(cfg, name)
        ft = scene.frames[name]
        n_nominal = int(ft.nominal_index[-1]) + 1
        cameras[name] = {
            "camera_file": f"{name}_camera.yaml", "video": f"{name}.mp4",
            "frames_csv": f"frames_{name}.csv", "width": ccfg.width, "height": ccfg.height,
            "fps_nominal": ccfg.fps, "n_frames": int(len(ft.pts)),
            "n_dropped": n_nominal - int(len(ft.pts)), "clock_offset_s": ccfg.clock_offset_s,
            "exposure_s": ccfg.exposure_s,
            "time_base": f"{TIME_BASE.numerator}/{TIME_BASE.denominator}",
            "audio": bool(cfg.audio.enabled),
            "position_m": scene.cameras[name].centre_g().tolist(),
            **sensor_document(scene, name),
        }
    throws = [{
        "throw": th.throw, "range": th.range_name, "hold_start_s": th.hold_start_s,
        "release_s": th.release_s, "end_s": th.end_s, "release_m": th.release_m.tolist(),
        "launch_velocity_mps": th.launch_velocity_mps.tolist(), "n_bounces": len(th.bounces),
    } for th in scene.motion.throws]
    return {
        "format": FORMAT, "version": VERSION, "generator": f"simulate {__version__}",
        "seed": cfg.seed, "preset": cfg.preset,
        "ball_diameter_m": cfg.ball.diameter_m, "gravity_mps2": cfg.gravity_mps2,
        "drag": cfg.ball.drag_coefficient > 0, "duration_s": scene.motion.duration_s,
        "robot_pose": {"x_m": float(pose.position_m[0]), "y_m": float(pose.position_m[1]),
                       "z_m": float(pose.position_m[2]), "yaw_rad": pose.yaw_rad,
                       "pitch_rad": pose.pitch_rad, "roll_rad": pose.roll_rad},
        "grid_file": "grid.json",
        "grid_laid_file": LAID_FILE if scene.laid is not None else None,
        "grid_laying": None if scene.laid is None else scene.laid.document()["laying"],
        "cameras": cameras, "throws": throws,
        "config": to_dict(cfg), "files": list(scene.files),
    }


ROW_TIME_CONVENTION = ("pts is the centre of row 0's exposure; row v (pixel-centre rows, 0 at "
                       "the top) is exposed at pts + rolling_shutter_readout_s * v / height")


def sensor_document(scene: Scene, name: str) -> dict[str, Any]:
    """A camera's shutter, light and auto-exposure keys of ``scene.json``."""
    ccfg = _camera_cfg(scene.config, name)
    light, plan = scene.light[name], scene.exposure[name]
    return {
        "rolling_shutter_readout_s": ccfg.readout_s, "row_time_convention": ROW_TIME_CONVENTION,
        "flicker_hz": light.flicker_hz, "flicker_depth": light.depth,
        "flicker_phase_rad": light.phase_rad,
        "exposure_steps": [{"frame": k, "exposure_s": float(plan.exposure_s[k]),
                            "gain": float(plan.gain[k])} for k in plan.steps],
    }


def load_scene(path: str | os.PathLike) -> dict[str, Any]:
    """Read a ``scene.json`` (the file, or the experiment folder holding it).

    Raises
    ------
    InputError
        Missing file, invalid JSON, or not a simulator scene.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "scene.json"
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such file", str(p)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a readable JSON file ({type(exc).__name__})", str(p)) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"not a simulator scene (format is not {FORMAT!r})", str(p))
    return doc


def robot_pose_from_scene(scene: dict[str, Any]) -> RobotPose:
    """The webcam's :class:`hitme.camera.RobotPose` from a loaded ``scene.json``.

    Examples
    --------
    >>> pose = robot_pose_from_scene({"robot_pose": {"x_m": 0, "y_m": 0, "z_m": 0.1,
    ...     "yaw_rad": 0.5, "pitch_rad": 0.0, "roll_rad": 0.0}})
    >>> pose.position_m.tolist(), pose.yaw_rad
    ([0.0, 0.0, 0.1], 0.5)
    """
    try:
        r = scene["robot_pose"]
        return RobotPose(np.array([r["x_m"], r["y_m"], r["z_m"]], dtype=np.float64),
                         float(r["yaw_rad"]), float(r["pitch_rad"]), float(r["roll_rad"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"scene.json has no valid robot_pose ({exc})") from None


# --- the whole experiment ------------------------------------------------------------------


def run_experiment(config: SceneConfig, outdir: str | os.PathLike, *, force: bool = False,
                   progress: Callable | None = None,
                   outputs: Outputs | None = None) -> ExperimentResult:
    """Simulate one experiment and write its files into ``outdir`` (created if missing).

    Parameters
    ----------
    config : SceneConfig
    outdir : path-like
    force : bool
        Replace existing output files (otherwise an existing one is an error, before any work).
    progress : callable, optional
        ``progress(iterable, total, desc)`` wrapper for the frame loops.
    outputs : Outputs, optional
        A larger command's outputs, ``outdir`` declared in it (:func:`declare_experiment`):
        the files are staged there and published with the others. Without it they are
        published together when the experiment is complete.

    Raises
    ------
    ConfigError, SceneError, OverwriteError, InputError
        Before anything is written.
    """
    if outputs is None:
        with Outputs(force=force) as own:
            declare_experiment(own, outdir)
            return run_experiment(config, outdir, progress=progress, outputs=own)
    out = Path(outdir)
    scene = plan_scene(config)
    tables = {
        "truth_bounces.csv": truth_bounces(scene),
        "truth_trajectory.csv": truth_trajectory(scene),
        "frames_overhead.csv": frames_table(scene.frames["overhead"], scene.exposure["overhead"]),
        "frames_webcam.csv": frames_table(scene.frames["webcam"], scene.exposure["webcam"]),
    }
    tmp = {name: outputs.stage(out / name) for name in scene.files}
    for name in CAMERAS:
        render_video(scene, name, tmp[f"{name}.mp4"], progress)
        save_camera(tmp[f"{name}_camera.yaml"], scene.cameras[name])
    save_grid(tmp["grid.json"], scene.grid)
    if scene.laid is not None:
        tmp[LAID_FILE].write_text(json.dumps(scene.laid.document(), indent=2) + "\n",
                                  encoding="utf-8")
    for name, table in tables.items():
        table.to_csv(tmp[name], index=False, float_format="%.12g")
    tmp["scene.json"].write_text(
        json.dumps(scene_document(scene), indent=2) + "\n", encoding="utf-8")
    return ExperimentResult(out, scene.files, {k: len(v.pts) for k, v in scene.frames.items()},
                            len(scene.motion.bounces()), scene.motion.duration_s)


def declare_experiment(outputs: Outputs, outdir: str | os.PathLike,
                       option: str = "-o") -> Path:
    """Declare an experiment's folder and files in ``outputs`` (checked now, before work)."""
    return outputs.folder(outdir, option, names=FILES)

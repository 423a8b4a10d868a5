"""The tracker, frame to ``run.csv`` (paper §1): detect, locate, filter.

``track_video`` is the one library call behind ``track run``:

1. :func:`detect_video` decodes every frame (real timestamps, BGR) and finds the ball
   (:mod:`track.detect`), giving a table of circles;
2. :func:`locate` turns each circle into a position in frame P (:mod:`track.pinhole`);
3. :func:`track.tracker.filter_track` runs the Kalman filter over the circles of each frame
   (candidates), in segments, and computes the velocity (see :mod:`track.tracker`).

With a camera pose the gravity model is given the floor's height (:func:`contact_height`), so
it bounces on the floor within a segment.
"""

from __future__ import annotations

import enum
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from hitme.ballistics import G_STANDARD
from hitme.camera import CameraModel
from hitme.limits import check_ball_diameter, check_focal_px
from hitme.schemas import RUN_COLUMNS, RUN_VELOCITY_COLUMNS
from hitme.video import frame_size
from track.detect import DetectorConfig, detect_balls
from track.errors import NoBallError
from track.histogram import BallHistogram
from track.models import GravityModel, PaperModel, gravity_in_paper_frame
from track.pinhole import (
    DEFAULT_BALL_DIAMETER_M,
    FocalCurves,
    PositionModel,
    ball_positions,
    ray_covariance,
)
from track.tracker import VelocitySource, filter_track
from track.video import read_frames

DETECTION_COLUMNS: tuple[str, ...] = ("frame", "t_s", "u_px", "v_px", "r_px", "distance")
"""Per-candidate columns of the detections table (plus ``rank``, ``x_m, y_m, z_m``, ``used``)."""
NIS_GATE_3DOF_999 = 16.266
"""99.9 % point of the chi-square distribution with 3 degrees of freedom."""


class FilterKind(enum.Enum):
    PAPER = "paper"
    """The six-state lag model of §1.5 (the default; reproduces Table 4)."""
    GRAVITY = "gravity"
    """Position and velocity with gravity known (§5)."""


@dataclass(frozen=True)
class TrackerConfig:
    """Everything ``track run`` needs besides the files.

    Attributes
    ----------
    ball_diameter_m : float
        The ball's diameter (docs/paper-errata.md, erratum 4), metres.
    position_model : PositionModel
    focal_px, principal_px : (float, float) or None
        Override or replace the camera file's ``f_x, f_y`` and ``c_x, c_y``; the principal
        point defaults to the image centre without a camera file.
    curves : FocalCurves
        For ``paper-curves``.
    detector : DetectorConfig
    filter : FilterKind
    velocity : VelocitySource or None
        Default: eq. 9 for the paper's model, the state's velocity for the gravity model.
    smooth : bool
        Rauch–Tung–Striebel smoothing of each segment (offline).
    paper_model : PaperModel
        α, β, γ, δ.
    accel_psd : float
        The gravity model's q, m²/s³ (its R is the paper model's γ, δ).
    gravity_mps2 : float
    gate_nis : float or None
        Restart a segment when the normalised innovation squared exceeds this; default none
        for the paper's model and the 99.9 % chi-square point for the gravity model.
    max_gap_s : float
        Restart when no ball was seen for longer than this.
    ray_noise : bool or None
        Per-measurement covariances from the ray model (:func:`track.pinhole.ray_covariance`)
        instead of the constant R; default on for the gravity model, off for the paper's.
    sigma_r_px, sigma_centre_px : float
        Radius and centre standard deviations of the ray model, pixels (3 px: the Hough
        transform's spread on a half-lit, motion-blurred ball, measured on simulator footage).
    use_floor : bool
        Gravity model, camera with a pose: restart with the velocity reflected where the
        prediction crosses the floor (a bounce).
    start, stop, step : int
        Frames to search (``stop`` None for all).
    """

    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M
    position_model: PositionModel = PositionModel.PINHOLE
    focal_px: tuple[float, float] | None = None
    principal_px: tuple[float, float] | None = None
    curves: FocalCurves = FocalCurves()
    detector: DetectorConfig = DetectorConfig()
    filter: FilterKind = FilterKind.PAPER
    velocity: VelocitySource | None = None
    smooth: bool = False
    paper_model: PaperModel = PaperModel()
    accel_psd: float = 0.5
    gravity_mps2: float = G_STANDARD
    gate_nis: float | None = field(default=None)
    max_gap_s: float = 0.25
    ray_noise: bool | None = None
    sigma_r_px: float = 3.0
    sigma_centre_px: float = 3.0
    use_floor: bool = True
    start: int = 0
    stop: int | None = None
    step: int = 1

    def __post_init__(self) -> None:
        if not self.ball_diameter_m > 0:
            raise ValueError("ball_diameter_m must be > 0")
        if not self.max_gap_s > 0:
            raise ValueError("max_gap_s must be > 0")
        if self.gate_nis is not None and not self.gate_nis > 0:
            raise ValueError("gate_nis must be > 0")
        if not (self.sigma_r_px > 0 and self.sigma_centre_px > 0):
            raise ValueError("sigma_r_px and sigma_centre_px must be > 0")

    @property
    def velocity_source(self) -> VelocitySource:
        if self.velocity is not None:
            return self.velocity
        return VelocitySource.EQ9 if self.filter is FilterKind.PAPER else VelocitySource.FILTER

    @property
    def ray_noise_model(self) -> bool:
        return self.filter is FilterKind.GRAVITY if self.ray_noise is None else self.ray_noise

    @property
    def gate(self) -> float | None:
        if self.gate_nis is not None:
            return self.gate_nis
        return NIS_GATE_3DOF_999 if self.filter is FilterKind.GRAVITY else None


@dataclass(frozen=True)
class TrackResult:
    """What ``track run`` produces.

    Attributes
    ----------
    run : DataFrame
        ``t_s, x_m, y_m, z_m, vx_mps, vy_mps, vz_mps`` in frame P, SI (the ``run.csv`` contract).
    detections : DataFrame
        One row per frame with a ball: ``frame, t_s, u_px, v_px, r_px, distance`` and the
        unfiltered position ``x_m, y_m, z_m``.
    frames_searched : int
    summary : dict
    """

    run: pd.DataFrame
    detections: pd.DataFrame
    frames_searched: int
    summary: dict


def detect_video(
    path: str | os.PathLike, hist: BallHistogram, detector: DetectorConfig | None = None,
    *, start: int = 0, stop: int | None = None, step: int = 1, progress: Callable | None = None,
) -> tuple[pd.DataFrame, int, tuple[int, int]]:
    """Find ball candidates in each frame: ``(detections, frames_searched, (width, height))``.

    ``detections`` has one row per circle that passed the colour check, ``rank`` 0 for the
    nearest in colour. ``progress(frames, total)`` wraps the frames (a progress bar).
    """
    detector = DetectorConfig() if detector is None else detector
    rows, searched, size = [], 0, (0, 0)
    frames = read_frames(path, start=start, stop=stop, step=step)
    for frame in progress(frames, None) if progress else frames:
        searched += 1
        size = (frame.image_bgr.shape[1], frame.image_bgr.shape[0])
        for rank, c in enumerate(detect_balls(frame.image_bgr, hist, detector)):
            rows.append((frame.index, frame.t_s, c.u_px, c.v_px, c.r_px, c.distance, rank))
    table = pd.DataFrame(rows, columns=[*DETECTION_COLUMNS, "rank"])
    return table.astype({"frame": int, "rank": int}), searched, size


def _intrinsics(config: TrackerConfig, camera: CameraModel | None, image_size):
    focal, principal = config.focal_px, config.principal_px
    if camera is not None:
        camera.check_image_size(*image_size)
        k = camera.camera_matrix
        focal = focal or (float(k[0, 0]), float(k[1, 1]))
        principal = principal or (float(k[0, 2]), float(k[1, 2]))
    if principal is None:
        principal = ((image_size[0] - 1) / 2.0, (image_size[1] - 1) / 2.0)
    return focal, principal


def locate(
    detections: pd.DataFrame, config: TrackerConfig, camera: CameraModel | None,
    image_size: tuple[int, int],
) -> NDArray[np.float64]:
    """Positions ``(N, 3)`` in frame P of the detected circles."""
    if len(detections) == 0:
        return np.zeros((0, 3))
    focal, principal = _intrinsics(config, camera, image_size)
    return ball_positions(
        detections["u_px"].to_numpy(), detections["v_px"].to_numpy(),
        detections["r_px"].to_numpy(), model=config.position_model,
        ball_diameter_m=config.ball_diameter_m, camera=camera, focal_px=focal,
        principal_px=principal, curves=config.curves,
    )


def make_model(config: TrackerConfig, camera: CameraModel | None) -> PaperModel | GravityModel:
    """The motion model; gravity is rotated into frame P by the camera's pose when it has one."""
    if config.filter is FilterKind.PAPER:
        return config.paper_model
    rotation = camera.rotation() if camera is not None and camera.has_pose else None
    pm = config.paper_model
    return GravityModel(gravity_in_paper_frame(rotation, config.gravity_mps2), config.accel_psd,
                        pm.gamma, pm.delta)


def contact_height(camera: CameraModel | None, model, ball_diameter_m: float) -> float | None:
    """``up . p`` of the ball's centre when it touches the floor z_G = 0, or None without a pose.

    The camera centre is at height ``c_z`` above the floor, so the centre of a ball resting on
    it is ``c_z - d/2`` below the camera along the up direction.
    """
    if camera is None or not camera.has_pose or not isinstance(model, GravityModel):
        return None
    return -(float(camera.centre_g()[2]) - ball_diameter_m / 2.0)


@dataclass(frozen=True)
class _FrameCandidates:
    """The detections grouped by frame, in time order, as :func:`filter_track` takes them.

    Attributes
    ----------
    rows : list of ndarray
        Per frame, the detection table's row positions of its candidates (rank order).
    t_s : ndarray, shape (F,)
    z_m : list of ndarray, shape (M_k, 3)
    cov : list of ndarray, shape (M_k, 3, 3), or None
    """

    rows: list[NDArray[np.int64]]
    t_s: NDArray[np.float64]
    z_m: list[NDArray[np.float64]]
    cov: list[NDArray[np.float64]] | None

    @classmethod
    def group(cls, detections: pd.DataFrame, z_m: NDArray[np.float64],
              cov: NDArray[np.float64] | None) -> _FrameCandidates:
        frames = detections.groupby("frame", sort=True).indices
        rows = [frames[f] for f in sorted(frames)]
        t_s = np.array([detections["t_s"].iloc[r[0]] for r in rows])
        return cls(rows, t_s, [z_m[r] for r in rows], None if cov is None else [cov[r] for r in rows])

    def used(self, n_detections: int, filtered: pd.DataFrame) -> NDArray[np.bool_]:
        """Which detections the filter kept (one per row of ``filtered``)."""
        used = np.zeros(n_detections, dtype=bool)
        for k, c in zip(filtered["index"], filtered["candidate"], strict=True):
            used[self.rows[k][c]] = True
        return used


def _ray_covariances(config: TrackerConfig, camera: CameraModel | None,
                     image_size: tuple[int, int], z_m: NDArray[np.float64],
                     r_px: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-detection covariances ``(N, 3, 3)`` of the ray model, with the mean focal length."""
    focal, _ = _intrinsics(config, camera, image_size)
    if focal is None:  # no camera and no --focal: the paper's curves' a
        focal = (float(config.curves.a), float(config.curves.a))
    return ray_covariance(z_m, r_px, 0.5 * sum(focal), sigma_r_px=config.sigma_r_px,
                          sigma_centre_px=config.sigma_centre_px)


def _summary_counts(searched: int, detections: pd.DataFrame, filtered: pd.DataFrame,
                    image_size: tuple[int, int]) -> dict:
    """The summary's counts: frames, candidates, rows, segments, and the image size."""
    return {
        "frames_searched": searched,
        "frames_with_ball": int(detections["frame"].nunique()) if len(detections) else 0,
        "candidates": len(detections),
        "rows": len(filtered),
        "segments": int(filtered["segment"].nunique()) if len(filtered) else 0,
        "image_size_px": list(image_size),
    }


def _summary_settings(config: TrackerConfig, model: PaperModel | GravityModel,
                      floor_m: float | None, ray_noise: bool) -> dict:
    """The summary's record of how the track was made."""
    return {
        "filter": config.filter.value,
        "velocity": config.velocity_source.value,
        "smooth": config.smooth,
        "position_model": config.position_model.value,
        "ball_diameter_m": config.ball_diameter_m,
        "gravity_p_mps2": (model.gravity_p.tolist() if isinstance(model, GravityModel) else None),
        "floor_contact_height_m": floor_m,
        "measurement_noise": "ray" if ray_noise else "constant R",
    }


def check_footage(path: str | os.PathLike, config: TrackerConfig,
                  camera: CameraModel | None) -> tuple[int, int]:
    """The video's frame size (from its header) against the camera file, and the physical
    options against the footage, before any frame is decoded: ``(width, height)``.

    Raises
    ------
    VideoError
        Unreadable video.
    InputError
        A camera file for another image size; a ball diameter no thrown ball has; a
        ``focal_px`` whose field of view across the frame no lens gives
        (:mod:`hitme.limits`).
    """
    width, height = frame_size(path)
    if camera is not None:
        camera.check_image_size(width, height)
    check_ball_diameter(config.ball_diameter_m)
    if config.focal_px is not None:
        check_focal_px(config.focal_px[0], width)
    return width, height


def track_video(
    path: str | os.PathLike, hist: BallHistogram, config: TrackerConfig = TrackerConfig(),
    camera: CameraModel | None = None, *, allow_empty: bool = False,
    progress: Callable | None = None,
) -> TrackResult:
    """Run the whole tracker on a video: detect, locate, filter (the module's three steps).

    Raises
    ------
    VideoError
        Unreadable video.
    NoBallError
        No ball in any searched frame, unless ``allow_empty``.
    InputError
        From :func:`check_footage`, before any frame is decoded.
    """
    check_footage(path, config, camera)
    t0 = time.perf_counter()
    detections, searched, size = detect_video(
        path, hist, config.detector, start=config.start, stop=config.stop, step=config.step,
        progress=progress,
    )
    t_detect = time.perf_counter() - t0
    if len(detections) == 0 and not allow_empty:
        raise NoBallError(searched, str(path))
    z = locate(detections, config, camera, size)
    detections = detections.assign(x_m=z[:, 0], y_m=z[:, 1], z_m=z[:, 2])
    model = make_model(config, camera)
    covariances = (_ray_covariances(config, camera, size, z, detections["r_px"].to_numpy())
                   if config.ray_noise_model and len(detections) else None)
    per_frame = _FrameCandidates.group(detections, z, covariances)
    floor = contact_height(camera, model, config.ball_diameter_m) if config.use_floor else None
    filtered = filter_track(
        per_frame.t_s, per_frame.z_m, model, cov=per_frame.cov, gate=config.gate,
        max_gap_s=config.max_gap_s, smooth=config.smooth, velocity=config.velocity_source,
        contact_height_m=floor,
    )
    detections = detections.assign(used=per_frame.used(len(detections), filtered))
    run = filtered[[*RUN_COLUMNS, *RUN_VELOCITY_COLUMNS]].reset_index(drop=True)
    summary = {
        "video": str(path),
        **_summary_counts(searched, detections, filtered, size),
        **_summary_settings(config, model, floor, covariances is not None),
        "detect_fps": searched / t_detect if t_detect > 0 else None,
        "frame": "P (x right, y forward, z up), metres, seconds on the video's clock",
    }
    return TrackResult(run, detections, searched, summary)

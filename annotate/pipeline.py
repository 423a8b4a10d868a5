"""``annotate bounces`` as one library call: video -> camera -> ball track -> bounce events.

:func:`annotate_bounces` is five named steps:

1. decode pass (:func:`_decode_pass`): the video is decoded once and every frame goes to the
   ball detector (:mod:`annotate.ball`). Beside the decoding, a worker thread detects the
   first frame's tags and solves the camera from them (:mod:`annotate.rectification`: tag
   corners matched to grid.json, pose by PnP with ``--camera`` or calibration, residuals
   and leave-one-tag-out), reads the audio track, and measures the drift of the tags on a
   keyframe every ``keyframe_every_s`` (:mod:`annotate.drift`: a camera that moved is an
   error, not a silently wrong annotation). Without ``--camera`` it also refines the first
   keyframe's tags on each later keyframe (up to :data:`annotate.keyframes.MAX_KEYFRAMES`),
   and after the pass the camera is calibrated again from all keyframes' corners pooled
   (:mod:`annotate.keyframes`: a static camera sees the same image points on each); then the
   timing (:func:`_timing`: the real timestamps, VFR, dropped and duplicated frames) and
   the camera (:func:`_camera`);
2. fit throws (:func:`_fit_throws`): the detections cut into throws
   (:mod:`annotate.throws`), the focal length self-calibrated by gravity when the tags
   cannot fix it, each throw's bounces fitted (:func:`annotate.selection.fit_throw`);
3. pool drag (:func:`_pool_drag`): the drag constant is the ball's, shared by the throws;
4. table (:func:`_bounce_table`): bounces.csv's columns, the camera's uncertainty added to
   the floor-point covariance, optionally the bounce times refined by the impact sounds
   (:mod:`annotate.audio`);
5. summary (:func:`_summary`): what ``--json`` prints.
"""

from __future__ import annotations

import enum
import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from annotate import ball as ballmod
from annotate import readout as rs
from annotate.audio import refine_table
from annotate.colour import YELLOW_CBCR
from annotate.corners import FRAME_QUAD_DECIMATE
from annotate.drift import DriftMonitor
from annotate.errors import BallNotFoundError, RectificationError
from annotate.fit import BounceFit
from annotate.flicker import RowProfiles
from annotate.keyframes import MAX_KEYFRAMES, add_missed_tags, keyframe_corners, missed_tags, pool_corners
from annotate.rectification import (
    Rectification,
    floor_covariance,
    rectify_tags,
)
from annotate.throwfits import fit_at_readout, time_correlation
from annotate.throws import Track
from annotate.video import probe, read_frames
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M
from hitme.camera import CameraModel
from hitme.camerafile import load_camera
from hitme.errors import VideoError
from hitme.gridfile import GridSpec, load_grid
from hitme.limits import check_ball_diameter, check_ball_image, check_exposure
from hitme.schemas import BOUNCE_CORRELATION_COLUMNS, BOUNCES_COLUMNS
from hitme.tags import detect_tags
from hitme.video import timing_report

if TYPE_CHECKING:
    import pandas as pd

    from annotate.video import VideoInfo


class AudioMode(enum.StrEnum):
    """What the video's audio track is used for (``--audio``)."""

    OFF = "off"
    """Not read: times from the video alone."""
    ESTIMATE_OFFSET = "estimate-offset"
    """The audio-video offset of the container is measured from the bounces."""
    TRUST_SYNC = "trust-sync"
    """The container's audio and video clocks are taken as synchronous."""


@dataclass(frozen=True)
class AnnotateConfig:
    """Everything ``annotate bounces`` needs.

    Attributes
    ----------
    video, grid : path
    camera : path or None
        Camera file with intrinsics (its pose, if any, is re-solved from the tags).
    ball_diameter_m : float
    keyframe_every_s : float
        Tag re-detection period.
    max_drift_px : float
        Median tag displacement between keyframes that means the camera moved.
    exposure_s : float or None
        Exposure time; None reads it from the ball's motion blur.
    gap_s : float
        A gap without the ball this long ends a throw.
    tag_backend : str
    fit_drag : bool
    ball_cbcr : (float, float)
        The ball's colour (Cb, Cr).
    chroma_siting : str
        Where the video's chroma samples lie (``--chroma-siting``;
        :attr:`annotate.ball.BallConfig.chroma_siting`).
    audio : AudioMode
        (Its value as a string is accepted too.)
    readout_s : float or None
        Rolling shutter readout (``--readout``); None takes the camera file's
        ``rolling_shutter_readout_s``, or estimates it from the footage when that is absent.

    Raises
    ------
    ValueError
        ``audio`` is not one of :class:`AudioMode`'s values.
    """

    video: str | os.PathLike
    grid: str | os.PathLike
    camera: str | os.PathLike | None = None
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M
    keyframe_every_s: float = 2.0
    max_drift_px: float = 1.5
    exposure_s: float | None = None
    gap_s: float = 0.2
    readout_s: float | None = None
    tag_backend: str = "apriltag"
    fit_drag: bool = True
    ball_cbcr: tuple[float, float] = YELLOW_CBCR
    chroma_siting: str = "center"
    audio: AudioMode = AudioMode.ESTIMATE_OFFSET

    def __post_init__(self) -> None:
        object.__setattr__(self, "audio", AudioMode(self.audio))


@dataclass
class AnnotateResult:
    """Bounces, the summary, and what the debug output draws.

    Attributes
    ----------
    columns : dict of str to ndarray
        The bounces table column by column: BOUNCES_COLUMNS, the within-bounce correlations
        and, with audio, the video-only and audio times. :attr:`bounces` is the same table
        as a DataFrame (the command writes ``columns`` directly and never imports pandas).
    summary : dict
    rectification : annotate.rectification.Rectification
    detections : list of annotate.ball.BallObservation
        Every frame's ball detection; :attr:`observations` as a DataFrame.
    fits : list of (Track, BounceFit)
    keyframe_y : ndarray of uint8, optional
    warnings : list of str
    """

    columns: dict[str, NDArray]
    summary: dict
    rectification: Rectification
    detections: list[ballmod.BallObservation]
    fits: list[tuple[Track, BounceFit]]
    keyframe_y: NDArray[np.uint8] | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def bounces(self) -> pd.DataFrame:
        """The bounces table (``bounces.csv``'s (docs/formats.md) columns first)."""
        import pandas as pd

        return pd.DataFrame(self.columns)

    @property
    def observations(self) -> pd.DataFrame:
        """One row per frame with a ball detection (the fields of BallObservation)."""
        import pandas as pd

        return pd.DataFrame([o.__dict__ for o in self.detections])


@dataclass(frozen=True)
class _Inputs:
    """What the annotation reads before the frame pass: the config, the video's name and
    properties, the grid and the camera file (checked against the video's size)."""

    cfg: AnnotateConfig
    video: str
    info: VideoInfo
    spec: GridSpec
    camera_in: CameraModel | None
    stated: rs.Readout | None
    """The readout ``--readout`` or the camera file states (None: estimate it)."""
    camera_warnings: tuple[str, ...] = ()
    """Said while reading the camera file (an image size taken from the video)."""

    @classmethod
    def read(cls, cfg: AnnotateConfig) -> _Inputs:
        video = str(cfg.video)
        check_ball_diameter(cfg.ball_diameter_m)
        info = probe(video)
        spec = load_grid(cfg.grid)
        notes: list[str] = []
        camera_in = load_camera(cfg.camera, video, notes.append) if cfg.camera is not None else None
        if camera_in is not None:
            camera_in.check_image_size(info.width, info.height)
        # Checked against the container's frame rate, before any decoding (2 % slack: an
        # average over a variable frame rate).
        fps = info.average_fps if info.average_fps > 0 else 30.0
        stated = rs.stated(cfg.readout_s, camera_in, 1.02 / fps)
        if cfg.exposure_s is not None:
            check_exposure(cfg.exposure_s, 1.0 / fps)
        return cls(cfg, video, info, spec, camera_in, stated, tuple(notes))


@dataclass
class _FramePass:
    """What the decode pass leaves: per-frame times and detections, the worker's jobs."""

    times: list[float] = field(default_factory=list)
    same: list[bool] = field(default_factory=list)
    """Per frame: its picture is identical to the previous one (a duplicated frame)."""
    obs: list[ballmod.BallObservation] = field(default_factory=list)
    key_y: NDArray[np.uint8] | None = None
    tag_job: Future | None = None
    rect_job: Future | None = None
    monitor_job: Future | None = None
    audio_job: Future | None = None
    drift_jobs: list[Future] = field(default_factory=list)
    key_t: float = 0.0
    """The first keyframe's time."""
    corner_jobs: list[tuple[float, Future]] = field(default_factory=list)
    """Later keyframes' times and their tag corners (without ``--camera``: to be pooled)."""
    pooled_job: Future | None = None
    """The camera from the pooled corners, queued once the last keyframe to pool is in."""
    rows: RowProfiles = field(default_factory=RowProfiles)
    """Per frame: its rows' mean luma (flicker and exposure steps, :mod:`annotate.flicker`)."""


def _corr(cov: float, sa: float, sb: float) -> float:
    return float(np.clip(cov / (sa * sb), -1.0, 1.0)) if sa > 0 and sb > 0 else 0.0


def _mm_per_px(tags, spec) -> float:
    """Floor millimetres per pixel at the tags (their printed size over their image size)."""
    c = tags.corners_px
    if len(c) == 0 or not spec.tags:
        # No scale (a grid.json without tags): the matching of the tags says what is wrong.
        return float("nan")
    side_px = float(np.linalg.norm(np.roll(c, -1, axis=1) - c, axis=2).mean())
    tag_m = float(np.mean([t.size_m for t in spec.tags]))
    return 1e3 * tag_m / side_px if side_px > 0 else float("nan")


def _found_tags(tag_job, video: str):
    """The first keyframe's tags from the worker; RectificationError when there are none."""
    tags = tag_job.result()
    if tags is None or len(tags) == 0:
        raise RectificationError("no grid tag found on the first frame (is the grid in view?)",
                                 video)
    return tags


def _drift_monitor(tag_job, key_t: float, key_y, inp: _Inputs) -> DriftMonitor:
    """The drift monitor referenced to the first keyframe (its tags from the worker)."""
    tags = _found_tags(tag_job, inp.video)
    return DriftMonitor(key_t, key_y, tags.corners_px, inp.cfg.max_drift_px,
                        _mm_per_px(tags, inp.spec), source=inp.video)


def _measure_drift(monitor_job, t_s: float, y: NDArray[np.uint8]) -> float:
    """One later keyframe's drift (raises CameraMovedError), once the monitor exists."""
    return monitor_job.result().measure(t_s, y)


def _rectify(tag_job, inp: _Inputs):
    """(matched corners, Rectification) from the first keyframe's tags."""
    return rectify_tags(_found_tags(tag_job, inp.video), inp.spec, inp.camera_in,
                        inp.info.width, inp.info.height, inp.video,
                        grid_source=str(inp.cfg.grid))


def _keyframe_corners(tag_job, y: NDArray[np.uint8], inp: _Inputs):
    """The first keyframe's tags refined on a later keyframe, and the grid tags the first
    keyframe missed found on it (annotate.keyframes)."""
    first = _found_tags(tag_job, inp.video)
    return (keyframe_corners(y, first.corners_px, inp.spec.family),
            missed_tags(y, first.ids, inp.spec.tag_corners_m()[0], inp.spec.family,
                        inp.cfg.tag_backend))


def _later_keyframe(fp: _FramePass, pool: ThreadPoolExecutor, t_s: float,
                    y: NDArray[np.uint8], inp: _Inputs) -> None:
    """Queue a later keyframe's drift check and, without a camera file, its tag corners."""
    y = y.copy()
    fp.drift_jobs.append(pool.submit(_measure_drift, fp.monitor_job, t_s, y))
    if inp.camera_in is None and len(fp.corner_jobs) < MAX_KEYFRAMES - 1:
        fp.corner_jobs.append((t_s, pool.submit(_keyframe_corners, fp.tag_job, y, inp)))
        if len(fp.corner_jobs) == MAX_KEYFRAMES - 1:  # beside the rest of the decoding
            fp.pooled_job = pool.submit(lambda: _pooled(fp, inp, *fp.rect_job.result()))


def _first_keyframe(fp: _FramePass, pool: ThreadPoolExecutor, t_s: float, y: NDArray[np.uint8],
                    inp: _Inputs) -> None:
    """Queue the first keyframe's jobs: its tags, the drift monitor and the camera from
    them, and the audio track (one worker: they run in this order)."""
    cfg = inp.cfg
    fp.key_y, fp.key_t = y.copy(), t_s
    fp.tag_job = pool.submit(detect_tags, fp.key_y, inp.spec.family, backend=cfg.tag_backend,
                             quad_decimate=FRAME_QUAD_DECIMATE)
    fp.monitor_job = pool.submit(_drift_monitor, fp.tag_job, t_s, fp.key_y, inp)
    fp.rect_job = pool.submit(_rectify, fp.tag_job, inp)
    if cfg.audio is not AudioMode.OFF and inp.info.has_audio:
        from annotate import audio

        fp.audio_job = pool.submit(audio.read_audio, inp.video)


def _decode_pass(inp: _Inputs, progress: Callable | None = None) -> _FramePass:
    """Decode every frame once: the ball detector on each, the keyframes to the worker."""
    cfg = inp.cfg
    detector = ballmod.BallDetector(ballmod.BallConfig(ball_cbcr=cfg.ball_cbcr,
                                                       chroma_siting=cfg.chroma_siting))
    # One worker, jobs run in the order submitted: the first keyframe's tags, the camera
    # from them, the audio track, then each later keyframe's drift. All of it runs beside
    # the decoding and the ball detector (the tag detector, OpenCV and FFmpeg release the
    # GIL), so after the frame pass only the bounce fits remain.
    pool = ThreadPoolExecutor(max_workers=1)
    fp = _FramePass()
    prev_thumb = None
    next_key = -np.inf
    try:
        frames = read_frames(inp.video)
        for frame in progress(frames, inp.info.frame_count_hint) if progress else frames:
            fp.times.append(frame.t_s)
            thumb = frame.y[::16, ::16]
            fp.same.append(prev_thumb is not None and bool(np.array_equal(thumb, prev_thumb)))
            prev_thumb = thumb
            if frame.t_s >= next_key:
                next_key = frame.t_s + cfg.keyframe_every_s
                if fp.tag_job is None:
                    _first_keyframe(fp, pool, frame.t_s, frame.y, inp)
                else:
                    _later_keyframe(fp, pool, frame.t_s, frame.y, inp)
            fp.rows.add(frame.y)
            o = detector.detect(frame)
            if o is not None:
                fp.obs.append(o)
    finally:
        # Let queued jobs finish (an error in the pass must not leave the worker behind).
        pool.shutdown(wait=True)
    return fp


def _timing(fp: _FramePass, video: str, warnings: list[str]):
    """The timing report of the pass (VideoError when the times are unusable)."""
    if not fp.times:
        raise VideoError("has no decodable frames", video)
    t_arr = np.asarray(fp.times)
    if np.any(np.diff(t_arr) < -1e-9):
        raise VideoError("timestamps go backwards", video)
    timing = timing_report(t_arr, np.asarray(fp.same))
    if timing.variable_frame_rate:
        warnings.append("variable frame rate: every time uses the frames' own timestamps")
    if timing.dropped:
        warnings.append(f"{sum(m for _, m in timing.dropped)} dropped frame(s) in "
                        f"{len(timing.dropped)} gap(s)")
    return timing


def _pooled(fp: _FramePass, inp: _Inputs, matched, rect: Rectification):
    """The camera calibrated again from every keyframe's corners pooled (annotate.keyframes),
    and the pooling's summary in ``rect.keyframes``; the first keyframe's when no other is
    pooled."""
    tags = fp.tag_job.result()
    later = [(t, *job.result()) for t, job in fp.corner_jobs]
    pooled = pool_corners(tags.corners_px, fp.key_t, [(t, c) for t, c, _ in later])
    kept = set(pooled.pooled_t_s)
    mean, added = add_missed_tags(tags, pooled.corners_px,
                                  [found for t, _, found in later if t in kept])
    if len(pooled.pooled_t_s) > 1 or added:
        matched, rect = rectify_tags(mean, inp.spec, inp.camera_in, inp.info.width,
                                     inp.info.height, inp.video, grid_source=str(inp.cfg.grid))
    return matched, replace(rect, keyframes={**pooled.summary(), "tags_added": list(added)})


def _camera(fp: _FramePass, inp: _Inputs, warnings: list[str]):
    """``(matched corners, rectification, drift summary)``: the worker's results, their
    errors raised in the order of the steps."""
    video = inp.video
    if fp.tag_job is None:
        raise RectificationError("no grid tag found on the first frame (is the grid in view?)",
                                 video)
    monitor = fp.monitor_job.result()
    for job in fp.drift_jobs:
        job.result()
    drift = monitor.summary()
    matched, rect = fp.rect_job.result()
    if fp.pooled_job is not None:
        matched, rect = fp.pooled_job.result()
    elif fp.corner_jobs:
        matched, rect = _pooled(fp, inp, matched, rect)
    warnings.extend(rect.warnings)
    return matched, rect, drift


def _bounce_table(fits: list[tuple[Track, BounceFit]], rect: Rectification,
                  ball_diameter_m: float) -> dict[str, NDArray]:
    """bounces.csv's columns (BOUNCES_COLUMNS and the within-bounce correlations)."""
    rows = []
    for n, (_, fit) in enumerate(fits, start=1):
        cov_pose = floor_covariance(rect, fit.xy_m, ball_diameter_m / 2)
        for k in range(len(fit.t_s)):
            ck = fit.covariance[k]
            st = np.sqrt(ck[0, 0])
            sx = np.sqrt(ck[1, 1] + cov_pose[k, 0, 0])
            sy = np.sqrt(ck[2, 2] + cov_pose[k, 1, 1])
            rows.append({
                "throw": n, "bounce": k + 1, "t_s": fit.t_s[k], "x_m": fit.xy_m[k, 0],
                "y_m": fit.xy_m[k, 1], "sigma_t_s": st, "sigma_x_m": sx,
                "sigma_y_m": sy, "frame": int(fit.frame[k]),
                "confidence": float(fit.confidence[k]), "source": "auto",
                # Within-bounce correlations of the fit (estimate reads them); the pose term
                # only touches x and y.
                "corr_tx": _corr(ck[0, 1], st, sx), "corr_ty": _corr(ck[0, 2], st, sy),
                "corr_xy": _corr(ck[1, 2] + cov_pose[k, 0, 1], sx, sy),
            })
    return {c: np.array([r[c] for r in rows]) for c in (*BOUNCES_COLUMNS,
                                                         *BOUNCE_CORRELATION_COLUMNS)}


def _summary(inp: _Inputs, fp: _FramePass, *, timing, rect: Rectification, drift: dict,
             exposure: float, drag: dict, audio: dict, fits: list[tuple[Track, BounceFit]],
             table: dict[str, NDArray], warnings: list[str]) -> dict:
    """What ``--json`` prints (docs/annotate.md, "Outputs")."""
    throws = [{
        "throw": n, "frames": len(tr.t_s), "inlier_frames": int(fit.inliers.sum()),
        "release_t_s": fit.release_t_s, "bounces": len(fit.t_s),
        "sigma_centre_px": fit.sigma_px, "sigma_radius_px": fit.sigma_r_px,
        "drag_per_m": fit.drag_per_m, "notes": fit.notes,
    } for n, (tr, fit) in enumerate(fits, start=1)]
    return {
        "video": {"path": inp.video, "width": inp.info.width, "height": inp.info.height,
                  "codec": inp.info.codec, "container_fps": inp.info.average_fps,
                  "chroma_siting": inp.cfg.chroma_siting},
        "timing": timing.as_dict(),
        "rectification": rect.summary(),
        "drift": {k: v for k, v in drift.items() if k != "per_keyframe"}
        | {"per_keyframe": drift["per_keyframe"]},
        "exposure_s": exposure,
        "drag": drag,
        "audio": audio,
        "diameter_m": inp.cfg.ball_diameter_m,
        "grid_size_m": inp.spec.size_m,
        "grid_cells": inp.spec.cells,
        "ball_detections": len(fp.obs),
        "throws": throws,
        "bounces": [dict(zip(table, row, strict=True))
                    for row in zip(*(c.tolist() for c in table.values()), strict=True)],
        "warnings": warnings,
    }


def annotate_bounces(cfg: AnnotateConfig, progress: Callable | None = None) -> AnnotateResult:
    """Run the whole annotation; raise an :class:`annotate.errors.AnnotateError` on bad input.

    Nothing is written here: the caller writes the returned table. ``progress(frames, total)``
    wraps the decoding pass (a progress bar).
    """
    inp = _Inputs.read(cfg)
    video = inp.video
    fp = _decode_pass(inp, progress)
    warnings: list[str] = list(inp.camera_warnings)
    timing = _timing(fp, video, warnings)
    matched, rect, drift = _camera(fp, inp, warnings)
    if not fp.obs:
        raise BallNotFoundError("no ball found in the video (is it the ball colour?)", video)
    # The diameter against the ball's image before any fit uses it (docs/annotate.md).
    check_ball_image(cfg.ball_diameter_m, [o.radius_px for o in fp.obs],
                     float(rect.camera.camera_matrix[0, 0]), float(rect.camera.centre_g()[2]))
    fps = 1.0 / timing.nominal_dt_s if timing.nominal_dt_s > 0 else 30.0
    timed = fit_at_readout(inp, fp, rect, matched, fps, warnings)
    rect = timed.rect
    table = _bounce_table(timed.fits, rect, cfg.ball_diameter_m)
    audio_summary = {"used": False}
    if fp.audio_job is not None:
        audio_summary = refine_table(table, timed.audio_track, rect.camera.centre_g(),
                                     cfg.audio is AudioMode.TRUST_SYNC, warnings,
                                     correlation=time_correlation(timed.fits),
                                     common_s=timed.shared_time_errors())
    summary = _summary(inp, fp, timing=timing, rect=rect, drift=drift, exposure=timed.exposure,
                       drag=timed.drag, audio=audio_summary, fits=timed.fits, table=table,
                       warnings=warnings)
    choice = timed.choice
    summary["readout"] = choice.readout.summary() | {"footage": choice.footage.summary()}
    summary["flicker"] = timed.flicker.summary()
    summary["budget"] = rs.budget(timed.fits, timed.per_throw, rect, choice.readout,
                                  cfg.ball_diameter_m / 2, audio_summary)
    return AnnotateResult(table, summary, rect, fp.obs, timed.fits, fp.key_y, warnings)



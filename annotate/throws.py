"""The ball's detections as throws: one :class:`Track` per throw, and the frames a fit can use.

Detections are cut into throws at gaps (:func:`split_throws`). Within a throw, a detection
whose radius is far from the throw's median (the ball half out of the image) is dropped and
a still run at the start (the ball held in the hand) is not flight (:func:`usable_frames`).
The exposure time, when not given, is read from the blur of the throws' fast frames
(:func:`exposure_from_blur`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hitme.camera import row_time_s

if TYPE_CHECKING:
    from annotate.ball import BallObservation
    from hitme.camera import CameraModel


MIN_LIT_GRADIENT = 1e-3
"""A throw's mean shading gradient (relative to its level, per radius) below this has no
direction (:meth:`Track.lit_direction`)."""

MIN_MOTION_PX = 5.0
"""A throw whose image moves less than this from its first frame to its last has no motion
direction (:meth:`Track.motion_direction`)."""


@dataclass(frozen=True)
class Track:
    """Image observations of one throw: times (N,), centres (N, 2) px, radii (N,) px, frames
    (N,); optionally each detection's shading gradient (N, 2) (``BallObservation.shade_u``,
    ``shade_v``: toward the ball's lit side; NaN where unknown, None for none at all) and the
    session's lit direction ``lit_uv`` (2,) (:func:`lit_direction`, over every throw's
    detections: the lights do not move, and one throw's gradients can be too weak to say);
    optionally each detection's saturated share (N,) (``BallObservation.saturated``: NaN where
    unknown, None for none at all)."""

    t_s: NDArray[np.float64]
    uv_px: NDArray[np.float64]
    r_px: NDArray[np.float64]
    frame: NDArray[np.int64]
    shade: NDArray[np.float64] | None = None
    lit_uv: NDArray[np.float64] | None = None
    saturated: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if self.uv_px.shape != (n, 2) or self.r_px.shape != (n,) or self.frame.shape != (n,):
            raise ValueError("Track arrays must have shapes (N,), (N, 2), (N,), (N,)")
        if self.shade is not None and self.shade.shape != (n, 2):
            raise ValueError("Track.shade must have shape (N, 2)")
        if self.saturated is not None and np.shape(self.saturated) != (n,):
            raise ValueError("Track.saturated must have shape (N,)")
        if self.lit_uv is not None and (np.shape(self.lit_uv) != (2,)
                                        or abs(float(np.hypot(*self.lit_uv)) - 1.0) > 1e-9):
            # bias_patterns scales the lit allowance by it: a unit vector, or it resizes it.
            raise ValueError("Track.lit_uv must be a unit vector of shape (2,)")

    def subset(self, keep) -> Track:
        # replace(), not the constructor: a field added later is carried without an edit here.
        return replace(self, t_s=self.t_s[keep], uv_px=self.uv_px[keep], r_px=self.r_px[keep],
                       frame=self.frame[keep],
                       shade=None if self.shade is None else self.shade[keep],
                       saturated=None if self.saturated is None else self.saturated[keep])

    def lit_direction(self) -> NDArray[np.float64] | None:
        """Unit vector (2,) toward the ball's lit side in the image: the session's
        (``lit_uv``), else from this track's own shading gradients (:func:`lit_direction`);
        None without either."""
        if self.lit_uv is not None:
            return self.lit_uv
        return None if self.shade is None else lit_direction(self.shade)

    def motion_direction(self) -> NDArray[np.float64] | None:
        """Unit vector (2,) of the image motion from the first frame to the last (the mean
        image velocity's direction); None when it is shorter than ``MIN_MOTION_PX``."""
        move = self.uv_px[-1] - self.uv_px[0]
        norm = float(np.hypot(*move))
        return move / norm if norm > MIN_MOTION_PX else None

    def saturated_share(self) -> float | None:
        """The mean of the detections' finite saturated shares; None without any."""
        sat = self.saturated
        if sat is None or not np.isfinite(sat).any():
            return None
        return float(np.nanmean(sat))

    def shifted_rows(self, readout_s: float, height: int) -> Track:
        """Each observation moved to its row's time: ``t + readout v / H`` (v its centre's
        row; ``hitme.camera.row_time_s``). From frame times, ``readout_s`` is the readout; from
        row times at one readout, the change of readout."""
        return replace(self, t_s=row_time_s(self.t_s, self.uv_px[:, 1], readout_s, height))


def lit_direction(shade: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Unit vector (2,) toward the ball's lit side in the image: the mean of the finite rows
    of the detections' shading gradients ``shade`` (N, 2); None without any, or when the
    mean is below ``MIN_LIT_GRADIENT``."""
    ok = np.isfinite(shade).all(axis=1)
    if not ok.any():
        return None
    g = shade[ok].mean(axis=0)
    n = float(np.hypot(*g))
    return g / n if n > MIN_LIT_GRADIENT else None


def split_throws(obs: Sequence[BallObservation], gap_s: float,
                 min_frames: int = 12) -> list[Track]:
    """Cut the detections into throws at gaps of ``gap_s`` or more (shorter runs are dropped).

    Each throw carries its detections' shading gradients and the session's lit direction,
    from all of them (:func:`lit_direction`)."""
    if not obs:
        return []
    t = np.array([o.t_s for o in obs])
    cuts = np.flatnonzero(np.diff(t) >= gap_s) + 1
    shade = np.array([[o.shade_u, o.shade_v] for o in obs], dtype=np.float64)
    saturated = np.array([o.saturated for o in obs], dtype=np.float64)
    lit = lit_direction(shade)
    out = []
    for part in np.split(np.arange(len(obs)), cuts):
        if len(part) < min_frames:
            continue
        sel = [obs[i] for i in part]
        out.append(Track(
            np.array([o.t_s for o in sel]),
            np.array([[o.u_px, o.v_px] for o in sel]),
            np.array([o.radius_px for o in sel]),
            np.array([o.frame for o in sel], dtype=np.int64),
            shade[part], lit, saturated[part],
        ))
    return out


def usable_frames(track: Track) -> tuple[Track, int, NDArray[np.bool_]]:
    """The frames the fit uses: not held in the hand, not a broken detection.

    A detection whose radius is far from the track's median (the ball partly outside the
    image, or cut by an occluder) is dropped. Returns the track, the number of held frames
    at its start, and the mask (over the input) of the frames kept.
    """
    med = float(np.median(track.r_px))
    sane = (track.r_px > 0.6 * med) & (track.r_px < 1.7 * med)
    sub = track.subset(sane)
    sub, n_held = drop_held(sub)
    kept = sane.copy()
    kept[np.flatnonzero(sane)[:n_held]] = False
    return sub, n_held, kept


def drop_held(track: Track, min_step_px: float = 2.0, min_run: int = 3) -> tuple[Track, int]:
    """Drop the frames at the start where the ball is held still (the thrower's hand).

    A ball in flight moves several pixels per frame; a held one moves by its detection
    noise. A run of at least ``min_run`` still steps that begins within the track's first
    frames (the ball may appear, part-transparent, half-way through an exposure) is the
    hold; it and everything before it are removed. A step is still when the ball moved less
    than ``min_step_px`` (the hand drifting) or stays within ``2 min_step_px`` of the run's
    median place: a held ball's detection can jump by a few pixels from frame to frame and
    back (the hand covering part of it, an auto-exposure's gain step), which a flight,
    moving on, never does. A hand that moves the ball before release is left to the fit's
    outlier rejection (:func:`annotate.robust.release_cut`).
    """
    uv = track.uv_px
    n = len(uv)
    end = -1
    for i in range(min(6, n)):
        j = i + 1
        while j < n and (np.linalg.norm(uv[j] - uv[j - 1]) < min_step_px or np.linalg.norm(
                uv[j] - np.median(uv[i:j], axis=0)) < 2 * min_step_px):
            j += 1
        if j - 1 - i >= min_run:
            end = max(end, j - 1)  # frames 0 .. j - 1 are held
    if end < 0:
        return track, 0
    keep = np.arange(n) > end
    return track.subset(keep), int(end + 1)


def exposure_from_blur(tracks: Sequence[Track], camera: CameraModel, obs_by_frame: dict,
                       fps: float) -> float:
    """Exposure from motion blur: blur length over image speed, median over fast frames.

    Along the motion the raw matte's variance is the disc's plus ``l^2 / 12`` (blur length
    ``l = e |v|``); across it, the disc's alone. A sphere off the optical axis images as an
    ellipse (axis ratio ``1 / cos(theta)`` along the radial direction), whose own anisotropy
    is subtracted before the difference.
    """
    ratios = []
    cx, cy = camera.camera_matrix[0, 2], camera.camera_matrix[1, 2]
    for tr in tracks:
        if len(tr.t_s) < 5:
            continue
        v = np.gradient(tr.uv_px, tr.t_s, axis=0)
        speed = np.linalg.norm(v, axis=1)
        n = camera.undistort_to_normalised(tr.uv_px)
        cos_t = 1.0 / np.sqrt(1.0 + (n**2).sum(axis=1))
        for i, f in enumerate(tr.frame):
            o = obs_by_frame.get(int(f))
            if o is None or not np.isfinite(o.cov_uu_px2) or speed[i] / fps < o.radius_px:
                continue
            cov = np.array([[o.cov_uu_px2, o.cov_uv_px2], [o.cov_uv_px2, o.cov_vv_px2]])
            u = v[i] / speed[i]
            w = np.array([-u[1], u[0]])
            e = np.array([o.u_px - cx, o.v_px - cy])
            e = e / max(np.linalg.norm(e), 1e-9)
            b = o.radius_px
            a = b / cos_t[i]
            ellipse = (b * b * np.eye(2) + (a * a - b * b) * np.outer(e, e)) / 4.0
            y = (u @ (cov - ellipse) @ u) - (w @ (cov - ellipse) @ w)
            if y > 0:
                ratios.append(np.sqrt(12.0 * y) / speed[i])
    if len(ratios) < 5:
        return 0.0
    return float(np.clip(np.median(ratios), 0.0, 1.0 / fps))

"""Calibration video: a ChArUco board held by hand, moving smoothly in front of a camera.

The board goes through a pose every :data:`SECONDS_PER_POSE`, drawn as
:func:`simulate.calibration.random_poses` draws them
(spread over the central 70 % of the image, tilted 10-50 degrees) in a continuous path: the
board centre on a cubic spline and its orientation on a rotation spline (both through the
poses, ordered so that each next pose is the nearest in the image), with a hand's rhythm:
it is held still for :data:`HOLD_FRACTION` of each pose-to-pose interval and moved between
with zero speed at both ends (a smoothstep in time). Each frame integrates the motion over
the camera's exposure (``blur_samples`` instants, the overhead renderer's motion blur), the
board texture-mapped through the lens exactly as :func:`simulate.calibration.render_views`
does (every pixel's undistorted ray meets the board's plane), then Gaussian sensor noise,
then H.264 at the camera's ``crf``. Only the pixels near the board are ray-cast; the rest of
the frame is the constant background the full render would give there (no ray reaches the
board). The shutter is global: a rolling-shutter camera is refused by the command.
"""

# R for rotations, as in hitme/camera.py.
# ruff: noqa: N806

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.camera import CameraModel
from hitme.charuco import CharucoBoard
from simulate.calibration import (
    BACKGROUND_BGR,
    MARGIN_SQUARES,
    NOISE_SIGMA,
    board_texture,
    random_poses,
)
from simulate.cameras import intrinsics, lens_coefficients
from simulate.config import OverheadConfig
from simulate.overhead import ROOM_FLOOR_BGR, FloorTexture
from simulate.render import pixel_rays

HOLD_FRACTION = 0.35
"""Of each interval between two poses, the part the board is held still at the first."""
SECONDS_PER_POSE = 1.5
SUPERSAMPLE = 2
"""Rays a pixel side for a still board; a moving one is sampled at its blur instants only
(they spread over the pixels it crosses)."""


@dataclass(frozen=True)
class Filming:
    """How the camera films: frame rate, exposure (motion blur), sensor noise, compression."""

    fps: float = 30.0
    exposure_s: float = 1.0 / 60.0
    blur_samples: int = 3
    noise_sigma: float = NOISE_SIGMA
    crf: int = 12


@dataclass(frozen=True)
class BoardPath:
    """The board's continuous path: its pose at any time of ``[0, duration_s]``.

    Attributes
    ----------
    board : CharucoBoard
    key_t_s : ndarray, shape (K,)
        When the board arrives at each key pose (it is then held for
        ``HOLD_FRACTION * SECONDS_PER_POSE``).
    key_rvecs, key_tvecs : ndarray, shape (K, 3)
        The key poses, board -> camera.
    duration_s : float
    """

    board: CharucoBoard
    key_t_s: NDArray[np.float64]
    key_rvecs: NDArray[np.float64]
    key_tvecs: NDArray[np.float64]
    duration_s: float

    def poses(self, t_s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Board -> camera ``(rvecs, tvecs)``, shape (N, 3) each, at times ``t_s`` (N,)."""
        from scipy.interpolate import CubicSpline
        from scipy.spatial.transform import Rotation, RotationSpline

        t = np.clip(np.asarray(t_s, np.float64), self.key_t_s[0], self.key_t_s[-1])
        k = np.clip(np.searchsorted(self.key_t_s, t, side="right") - 1, 0,
                    len(self.key_t_s) - 2)
        span = self.key_t_s[k + 1] - self.key_t_s[k]
        u = np.clip(((t - self.key_t_s[k]) / span - HOLD_FRACTION) / (1 - HOLD_FRACTION), 0, 1)
        s = k + u * u * (3 - 2 * u)  # smoothstep: zero speed on leaving and on arriving
        index = np.arange(len(self.key_t_s), dtype=np.float64)
        rot = Rotation.from_rotvec(self.key_rvecs)
        w, h = self.board.size_m
        centre = np.array([w / 2, h / 2, 0.0])
        centres = self.key_tvecs + rot.apply(centre)
        R = RotationSpline(index, rot)(s)
        c = CubicSpline(index, centres, axis=0)(s)
        return R.as_rotvec(), c - R.apply(centre)


def scene_camera(cfg: OverheadConfig) -> tuple[CameraModel, Filming]:
    """The overhead camera of a scene (``simulate experiment``'s, without its pose) and how it
    films: the same lens, image size, frame rate, exposure, blur instants, noise and ``crf``."""
    camera = CameraModel(intrinsics(cfg), lens_coefficients(cfg), cfg.width, cfg.height,
                         model=cfg.lens)
    return camera, Filming(cfg.fps, cfg.exposure_s, cfg.blur_samples, cfg.noise_sigma, cfg.crf)


def _nearest_order(points: NDArray[np.float64]) -> NDArray[np.int64]:
    """A greedy nearest-neighbour tour from the first point (a hand moves to a near pose)."""
    order, left = [0], list(range(1, len(points)))
    while left:
        d = np.linalg.norm(points[left] - points[order[-1]], axis=1)
        order.append(left.pop(int(np.argmin(d))))
    return np.array(order)


def plan_path(rng: np.random.Generator, camera: CameraModel, board: CharucoBoard,
              duration_s: float) -> BoardPath:
    """A hand-held path of ``duration_s`` through one key pose every :data:`SECONDS_PER_POSE`."""
    keys = max(3, int(round(duration_s / SECONDS_PER_POSE)) + 1)
    rvecs, tvecs = random_poses(rng, camera, board, keys)
    image_xy = np.array([cv2.projectPoints(tv[None], np.zeros(3), np.zeros(3),
                                           camera.camera_matrix, None)[0].ravel()
                         for tv in tvecs])
    order = _nearest_order(image_xy)
    return BoardPath(board, np.linspace(0.0, duration_s, keys), rvecs[order], tvecs[order],
                     float(duration_s))


def _outline_m(board: CharucoBoard, points_per_side: int = 16) -> NDArray[np.float64]:
    """Points along the edge of the printed sheet (board and white margin), board metres."""
    w, h = board.size_m
    m = MARGIN_SQUARES * board.square_m
    s = np.linspace(0.0, 1.0, points_per_side)
    xs, ys = -m + s * (w + 2 * m), -m + s * (h + 2 * m)
    edge = np.concatenate([np.column_stack([xs, np.full_like(xs, ys[0])]),
                           np.column_stack([xs, np.full_like(xs, ys[-1])]),
                           np.column_stack([np.full_like(ys, xs[0]), ys]),
                           np.column_stack([np.full_like(ys, xs[-1]), ys])])
    return np.column_stack([edge, np.zeros(len(edge))])


def _bbox(camera: CameraModel, outline: NDArray, rvecs: NDArray, tvecs: NDArray
          ) -> tuple[int, int, int, int] | None:
    """Pixel box ``(x0, y0, x1, y1)`` (end exclusive) holding the sheet at every pose."""
    pts = np.concatenate([camera.with_pose(rv, tv).project(outline)
                          for rv, tv in zip(rvecs, tvecs, strict=True)])
    x0, y0 = np.floor(pts.min(axis=0)).astype(int) - 3
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + 4
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, camera.width), min(y1, camera.height)
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def _render_crop(rays_padded: NDArray, sheet: _Sheet, rvec: NDArray, tvec: NDArray,
                 samples: int) -> NDArray[np.float32]:
    """The sheet in a crop of the image, ``samples^2`` rays a pixel, as
    :func:`simulate.overhead.render_floor` renders a floor (the same ray interpolation and
    bilinear texture sampling, the room's floor colour beyond the sheet), with the board
    plane's homography in place of its general ray-plane intersection: a normalised ray ``r``
    meets the plane at ``H^-1 r`` (``H = [r1 r2 t]``)."""
    h, w = rays_padded.shape[0] - 2, rays_padded.shape[1] - 2
    s = samples
    R = cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
    H = np.column_stack([R[:, 0], R[:, 1], np.asarray(tvec, np.float64)])
    T = (np.vstack([sheet.affine, [0.0, 0.0, 1.0]]) @ np.linalg.inv(H)).astype(np.float32)
    fine = cv2.resize(rays_padded.astype(np.float32), ((w + 2) * s, (h + 2) * s),
                      interpolation=cv2.INTER_LINEAR)[s:-s, s:-s]
    x, y = fine[..., 0], fine[..., 1]
    den = T[2, 0] * x + T[2, 1] * y + T[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (T[0, 0] * x + T[0, 1] * y + T[0, 2]) / den
        v = (T[1, 0] * x + T[1, 1] * y + T[1, 2]) / den
    behind = ~(den > 0)  # the ray meets the plane behind the camera, or never
    u[behind], v[behind] = -1e6, -1e6
    # Bilinear sampling is linear: the grey sheet on black plus the room's colour times what
    # is not sheet, two one-channel remaps (7 times faster than one of three channels).
    grey = cv2.remap(sheet.grey, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=0).astype(np.float32)
    cover = cv2.remap(sheet.ones, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=0).astype(np.float32) / 255.0
    img = grey[..., None] + (1.0 - cover)[..., None] * np.array(ROOM_FLOOR_BGR, np.float32)
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA) if s > 1 else img


@dataclass(frozen=True)
class _Sheet:
    """The board's texture as one grey channel, its coverage (255 on the sheet) and the
    affine map from board metres to their pixels."""

    grey: NDArray[np.uint8]
    ones: NDArray[np.uint8]
    affine: NDArray[np.float64]

    @staticmethod
    def of(texture: FloorTexture) -> _Sheet:
        grey = np.ascontiguousarray(texture.image[..., 0])
        return _Sheet(grey, np.full_like(grey, 255), texture.affine)


def render_video(camera: CameraModel, path: BoardPath, filming: Filming,
                 seed: int = 0) -> Iterator[tuple[float, NDArray[np.uint8]]]:
    """``(timestamp, BGR frame)`` of every frame: the board blurred over the exposure.

    Reproducible from ``seed`` (the noise; OpenCV's global generator is reseeded)."""
    # OpenCV's generator, seeded: a 1080p frame's noise in 10 ms rather than numpy's 60.
    cv2.setRNGSeed(seed)
    rays = pixel_rays(camera)
    sheet = _Sheet.of(board_texture(path.board))
    outline = _outline_m(path.board)
    back = 0.85 * np.array(ROOM_FLOOR_BGR, np.float64) + 0.15 * np.array(BACKGROUND_BGR,
                                                                         np.float64)
    n = max(1, filming.blur_samples) if filming.exposure_s > 0 else 1
    offsets = filming.exposure_s * ((np.arange(n) + 0.5) / n - 0.5)
    noise = np.empty((camera.height, camera.width), np.float32)
    for i in range(int(np.floor(path.duration_s * filming.fps + 1e-9)) + 1):
        t = i / filming.fps
        rvecs, tvecs = path.poses(t + offsets)
        # While the board is held the instants coincide: render that pose once.
        _, keep, counts = np.unique(np.round(np.hstack([rvecs, tvecs]), 12), axis=0,
                                    return_index=True, return_counts=True)
        weights = counts.astype(np.float32) / n
        cv2.randn(noise, 0.0, filming.noise_sigma)
        # Rounded and saturated as np.clip(np.rint(.)) would (OpenCV rounds half to even).
        img = cv2.merge([cv2.add(noise, float(b), dtype=cv2.CV_8U) for b in back])
        box = _bbox(camera, outline, rvecs[keep], tvecs[keep])
        if box is not None:
            x0, y0, x1, y1 = box
            acc = np.zeros((y1 - y0, x1 - x0, 3), np.float32)
            ss = SUPERSAMPLE if len(keep) == 1 else 1
            for j, wgt in zip(keep, weights, strict=True):
                acc += wgt * _render_crop(rays[y0:y1 + 2, x0:x1 + 2], sheet, rvecs[j],
                                          tvecs[j], ss)
            crop = (0.85 * acc + 0.15 * np.array(BACKGROUND_BGR, np.float32)
                    + noise[y0:y1, x0:x1, None])
            img[y0:y1, x0:x1] = np.clip(np.rint(crop), 0, 255).astype(np.uint8)
        yield t, img


def write_board_video(outdir, camera: CameraModel, path: BoardPath, filming: Filming,
                      outputs, seed: int = 0) -> dict[str, Path]:
    """Write ``board.mp4`` (the video, exact timestamps), ``camera_true.yaml`` (the exact
    camera) and ``poses.csv`` (each frame's board pose at its timestamp, the middle of its
    exposure) into ``outdir`` through ``outputs`` (:class:`hitme.outputs.Outputs`)."""
    import pandas as pd

    from hitme.camerafile import save_camera
    from hitme.fileio import write_csv_atomic
    from hitme.video import TIME_BASE, VideoWriter

    names = ("board.mp4", "camera_true.yaml", "poses.csv")
    out = outputs.folder(outdir, "-o", names=names)
    paths = {name: out / name for name in names}
    times = []
    with VideoWriter(outputs.stage(paths["board.mp4"]), camera.width, camera.height,
                     filming.fps, filming.crf) as video:
        for t, img in render_video(camera, path, filming, seed):
            video.write(img, round(t / TIME_BASE))
            times.append(t)
    save_camera(outputs.stage(paths["camera_true.yaml"]), camera)
    rvecs, tvecs = path.poses(np.array(times))
    table = pd.DataFrame(np.column_stack([rvecs, tvecs]),
                         columns=["rx", "ry", "rz", "tx_m", "ty_m", "tz_m"])
    table.insert(0, "t_s", times)
    table.insert(0, "frame", np.arange(len(table)))
    write_csv_atomic(outputs.stage(paths["poses.csv"]), table)
    return paths

"""Calibration footage: a ChArUco board waved in front of a camera with a distorting lens.

The camera is drawn at random (focal length, principal point off the centre, radial
distortion k1 down to -0.3, or an action camera's fisheye lens); the board is held at
``views`` poses spread over the image and tilted by up to :data:`MAX_TILT_DEG` about random
axes, at 0.45 to 0.9 m. Each view is the
board texture-mapped through the lens exactly as the overhead camera sees the floor grid
(:func:`simulate.overhead.render_floor`: every pixel's undistorted ray meets the board's
plane, ``samples x samples`` rays a pixel), plus Gaussian sensor noise. The camera file of
the truth is exact, so a calibration from the footage can be scored against it
(``benchmarks/bench_calibration.py``).
"""

# R, K as in hitme/camera.py.
# ruff: noqa: N806

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.camera import CameraModel
from hitme.charuco import CharucoBoard
from hitme.lens import FISHEYE, PINHOLE
from hitme.outputs import Outputs
from simulate.overhead import FloorTexture, render_floor
from simulate.render import pixel_rays

DEFAULT_BOARD = CharucoBoard(9, 6, 0.04, 0.03)
MAX_TILT_DEG = 50.0
MARGIN_SQUARES = 1
NOISE_SIGMA = 2.0
BACKGROUND_BGR = (90, 100, 110)


@dataclass(frozen=True)
class CalibrationFootage:
    """A simulated calibration session: the exact camera and every view's board pose.

    Attributes
    ----------
    camera : CameraModel
        The true camera (no pose).
    board : CharucoBoard
    rvecs, tvecs : ndarray, shape (V, 3)
        Board -> camera pose of each view.
    """

    camera: CameraModel
    board: CharucoBoard
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]


def random_camera(rng: np.random.Generator, width: int, height: int,
                  lens: str = PINHOLE) -> CameraModel:
    """A camera like a lab's: 60-75 deg horizontal field, principal point within 2 % of the
    image of its centre, barrel distortion k1 in [-0.3, -0.05]; or (``lens="fisheye"``) the
    action camera's fisheye (:data:`simulate.presets.ACTIONCAM_FISHEYE`, scaled to the image
    width) with f and k1..k4 each within 5 % and 20 % of it."""
    if lens == FISHEYE:
        return _random_fisheye(rng, width, height)
    f = width / (2 * np.tan(np.radians(rng.uniform(30.0, 37.5))))
    cx = (width - 1) / 2 + rng.uniform(-0.02, 0.02) * width
    cy = (height - 1) / 2 + rng.uniform(-0.02, 0.02) * height
    k1 = rng.uniform(-0.3, -0.05)
    d = np.array([k1, 0.3 * k1 ** 2, 0.0, 0.0, 0.0])
    return CameraModel(np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]]), d, width, height)


def _random_fisheye(rng: np.random.Generator, width: int, height: int) -> CameraModel:
    from simulate.presets import ACTIONCAM_FISHEYE

    f0, k0 = ACTIONCAM_FISHEYE
    f = f0 * width / 1920 * rng.uniform(0.95, 1.05)
    cx = (width - 1) / 2 + rng.uniform(-0.02, 0.02) * width
    cy = (height - 1) / 2 + rng.uniform(-0.02, 0.02) * height
    k = np.asarray(k0) * rng.uniform(0.8, 1.2, 4)
    return CameraModel(np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]]), k, width, height,
                       model=FISHEYE)


def _rotation(rng: np.random.Generator) -> NDArray[np.float64]:
    axis = rng.uniform(0, 2 * np.pi)
    tilt = np.radians(rng.uniform(10.0, MAX_TILT_DEG))
    roll = np.radians(rng.uniform(-30.0, 30.0))
    tilt_vec = tilt * np.array([np.cos(axis), np.sin(axis), 0.0])
    return cv2.Rodrigues(tilt_vec)[0] @ cv2.Rodrigues(np.array([0.0, 0.0, roll]))[0]


def random_poses(rng: np.random.Generator, camera: CameraModel, board: CharucoBoard,
                 views: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Board poses whose centre falls anywhere in the central 70 % of the image (through a
    fisheye lens, nearer by its focal length's ratio to a 67 deg lens's, so the board fills
    as much of the image)."""
    K = camera.camera_matrix
    nearer = K[0, 0] / (0.75 * camera.width) if camera.model == FISHEYE else 1.0
    w, h = board.size_m
    centre = np.array([w / 2, h / 2, 0.0])
    rvecs, tvecs = [], []
    for _ in range(views):
        u = rng.uniform(0.15, 0.85) * camera.width
        v = rng.uniform(0.15, 0.85) * camera.height
        ray = (np.append(camera.undistort_to_normalised([[u, v]])[0], 1.0)
               if camera.model == FISHEYE else np.linalg.solve(K, [u, v, 1.0]))
        depth = rng.uniform(0.45, 0.9) * max(w, h) / 0.36 * nearer
        R = _rotation(rng)
        tvecs.append(depth * ray - R @ centre)
        rvecs.append(cv2.Rodrigues(R)[0].ravel())
    return np.array(rvecs), np.array(tvecs)


def plan_footage(seed: int, width: int = 1280, height: int = 720, views: int = 40,
                 board: CharucoBoard = DEFAULT_BOARD, lens: str = PINHOLE) -> CalibrationFootage:
    """A random camera (its ``lens`` model) and ``views`` board poses, reproducible from
    ``seed``."""
    rng = np.random.default_rng(seed)
    camera = random_camera(rng, width, height, lens)
    rvecs, tvecs = random_poses(rng, camera, board, views)
    return CalibrationFootage(camera, board, rvecs, tvecs)


def board_texture(board: CharucoBoard, px_per_square: int = 120) -> FloorTexture:
    """The board with a white margin of :data:`MARGIN_SQUARES`, BGR, and its affine map from
    board metres (x right, y down) to texture pixels."""
    m = MARGIN_SQUARES * px_per_square
    gray = cv2.copyMakeBorder(board.image(px_per_square), m, m, m, m, cv2.BORDER_CONSTANT,
                              value=255)
    ppm = px_per_square / board.square_m
    affine = np.array([[ppm, 0.0, m - 0.5], [0.0, ppm, m - 0.5]])
    return FloorTexture(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), affine, ppm)


def render_views(footage: CalibrationFootage, samples: int = 2, noise_sigma: float = NOISE_SIGMA,
                 seed: int = 0) -> Iterator[NDArray[np.uint8]]:
    """Each view as a BGR frame (the board's plane is the renderer's floor, z = 0)."""
    rng = np.random.default_rng(seed)
    cam = footage.camera
    rays = pixel_rays(cam)
    texture = board_texture(footage.board)
    for rvec, tvec in zip(footage.rvecs, footage.tvecs, strict=True):
        posed = cam.with_pose(rvec, tvec)
        img = render_floor(posed, rays, texture, samples)
        img = 0.85 * img + 0.15 * np.array(BACKGROUND_BGR, np.float32)
        img += rng.normal(0.0, noise_sigma, img.shape[:2])[..., None].astype(np.float32)
        yield np.clip(np.rint(img), 0, 255).astype(np.uint8)


def write_footage(outdir: str | os.PathLike, footage: CalibrationFootage, samples: int = 2,
                  fps: float = 2.0, force: bool = False,
                  outputs: Outputs | None = None) -> dict[str, Path]:
    """Write ``board.mp4`` (one view a frame), ``camera_true.yaml`` (the exact camera) and
    ``poses.csv`` (each frame's board pose) into ``outdir``, all or none
    (:class:`hitme.outputs.Outputs`: a command's own, or one of this call)."""
    if outputs is None:
        with Outputs(force=force) as own:
            return write_footage(outdir, footage, samples, fps, force, own)
    import pandas as pd

    from hitme.camerafile import save_camera
    from hitme.fileio import write_csv_atomic
    from hitme.video import write_video

    names = ("board.mp4", "camera_true.yaml", "poses.csv")
    out = outputs.folder(outdir, "-o", names=names)
    paths = {name: out / name for name in names}
    frames = list(render_views(footage, samples))
    write_video(outputs.stage(paths["board.mp4"]), frames, np.arange(len(frames)) / fps, crf=12)
    save_camera(outputs.stage(paths["camera_true.yaml"]), footage.camera)
    table = pd.DataFrame(np.column_stack([footage.rvecs, footage.tvecs]),
                         columns=["rx", "ry", "rz", "tx_m", "ty_m", "tz_m"])
    table.insert(0, "frame", np.arange(len(table)))
    write_csv_atomic(outputs.stage(paths["poses.csv"]), table)
    return paths

"""The two cameras of a scene as :class:`hitme.camera.CameraModel`, and their pixel rays.

The overhead camera is placed by its centre and the floor point it looks at: its optical
axis points at ``look_at_m``, the image's up direction is the projection of +y_G (so a level
overhead view shows the grid like a map, x to the right, y up, tags upright), then the image is
rolled by ``roll_deg``. The webcam is the robot's camera (frame P) on the origin vertex,
described by a :class:`hitme.camera.RobotPose`; its G -> OpenCV pose is
``X_cv = paper_to_cv(pose.grid_to_paper(X_g))``.
"""

# Geometry keeps its symbols (R, C, L, A: rotation, centre, light, affine), as camera.py does.
# ruff: noqa: N803, N806

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.camera import CameraModel, RobotPose
from hitme.lens import FISHEYE, project_points
from simulate.config import CameraConfig, OverheadConfig, SceneConfig
from simulate.errors import SceneError


def intrinsics(cam: CameraConfig) -> NDArray[np.float64]:
    """The 3x3 camera matrix: fx = fy = ``focal_px``, principal point at the image centre
    (OpenCV pixel convention: ``((W - 1) / 2, (H - 1) / 2)``) plus ``principal_offset_px``.

    Examples
    --------
    >>> intrinsics(CameraConfig(width=640, height=480, focal_px=500.0))[:2].tolist()
    [[500.0, 0.0, 319.5], [0.0, 500.0, 239.5]]
    """
    cx = (cam.width - 1) / 2 + cam.principal_offset_px[0]
    cy = (cam.height - 1) / 2 + cam.principal_offset_px[1]
    return np.array([[cam.focal_px, 0.0, cx], [0.0, cam.focal_px, cy], [0.0, 0.0, 1.0]])


def look_at_rotation(centre_m, target_m, roll_deg: float = 0.0) -> NDArray[np.float64]:
    """Rotation G -> CV of a camera at ``centre_m`` looking at ``target_m``, image up ~ +y_G.

    Examples
    --------
    >>> look_at_rotation([0, 0, 3], [0, 0, 0]).round(6).tolist()  # straight down: a map view
    [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    """
    c = np.asarray(centre_m, dtype=np.float64)
    z = np.asarray(target_m, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0])
    if abs(up @ z) > 0.99:
        up = np.array([0.0, 0.0, 1.0])
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.stack([x, y, z])
    a = np.radians(roll_deg)
    roll = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
    return roll @ R


def lens_coefficients(cam: CameraConfig) -> NDArray[np.float64]:
    """The distortion coefficients of the camera's lens model (``distortion`` or
    ``fisheye_k``)."""
    return np.asarray(cam.fisheye_k if cam.lens == FISHEYE else cam.distortion, dtype=np.float64)


def overhead_camera(cfg: OverheadConfig) -> CameraModel:
    """The overhead camera's model with its pose."""
    R = look_at_rotation(cfg.position_m, cfg.look_at_m, cfg.roll_deg)
    tvec = -R @ np.asarray(cfg.position_m, dtype=np.float64)
    return CameraModel(intrinsics(cfg), lens_coefficients(cfg), cfg.width, cfg.height,
                       cv2.Rodrigues(R)[0].ravel(), tvec, rolling_shutter_readout_s=cfg.readout_s,
                       model=cfg.lens)


def robot_pose(cfg: SceneConfig) -> RobotPose:
    """The webcam's pose as the robot's frame P on the grid."""
    w = cfg.webcam
    return RobotPose(np.array([w.position_m[0], w.position_m[1], w.height_m]),
                     float(np.radians(w.yaw_deg)), float(np.radians(w.pitch_deg)),
                     float(np.radians(w.roll_deg)))


def webcam_camera(cfg: SceneConfig) -> CameraModel:
    """The webcam's model, its pose G -> CV derived from :func:`robot_pose`."""
    rvec, tvec = robot_pose(cfg).to_camera_pose()
    w = cfg.webcam
    return CameraModel(intrinsics(w), lens_coefficients(w), w.width, w.height, rvec, tvec,
                       rolling_shutter_readout_s=w.readout_s, model=w.lens)


def pixel_grid(width: int, height: int, samples: int = 1) -> NDArray[np.float64]:
    """Pixel positions ``(H * s, W * s, 2)`` of ``s x s`` sub-samples of every pixel.

    Sub-sample ``(a, b)`` of pixel ``(i, j)`` is at ``(i - 0.5 + (a + 0.5) / s, ...)``.

    Examples
    --------
    >>> pixel_grid(2, 1, 2)[0, :, 0].tolist()
    [-0.25, 0.25, 0.75, 1.25]
    """
    offs = (np.arange(samples) + 0.5) / samples - 0.5
    u = (np.arange(width)[:, None] + offs[None, :]).ravel()
    v = (np.arange(height)[:, None] + offs[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


def normalised_rays(camera: CameraModel, pixels: NDArray[np.float64]) -> NDArray[np.float64]:
    """Undistorted normalised coordinates ``(..., 2)`` of distorted pixels ``(..., 2)``.

    Undistorted to 1e-14 through the camera's lens model; for pixels outside the distortion
    model's valid region the iteration may not converge and the result is NaN.
    """
    shape = pixels.shape
    flat = pixels.reshape(-1, 2)
    n = camera.undistort_to_normalised(flat)
    # Reject points where the iteration did not converge: re-project and compare.
    pts = np.column_stack([n, np.ones(len(n))])
    back, _ = project_points(pts, np.zeros(3), np.zeros(3), camera.camera_matrix,
                             camera.distortion, camera.model)
    bad = np.linalg.norm(back.reshape(-1, 2) - flat, axis=1) > 1e-3
    n[bad] = np.nan
    return n.reshape(shape)


def max_normalised_radius(camera: CameraModel) -> float:
    """The largest normalised (undistorted) radius seen by any pixel of the image border."""
    w, h = camera.width, camera.height
    u = np.linspace(-0.5, w - 0.5, 33)
    v = np.linspace(-0.5, h - 0.5, 33)
    border = np.concatenate([
        np.column_stack([u, np.full_like(u, -0.5)]), np.column_stack([u, np.full_like(u, h - 0.5)]),
        np.column_stack([np.full_like(v, -0.5), v]), np.column_stack([np.full_like(v, w - 0.5), v]),
    ])
    n = normalised_rays(camera, border)
    return float(np.nanmax(np.linalg.norm(n, axis=1)))


def in_image(camera: CameraModel, points_g: NDArray, margin_px: float = 0.0) -> NDArray[np.bool_]:
    """Which points ``(N, 3)`` of G the camera images inside its frame.

    A point counts only if it is in front of the camera, its undistorted ray lies within the
    image's field of view (beyond it the distortion polynomial can fold far points back into
    the frame) and its projection is at least ``margin_px`` inside the border.
    """
    p = np.asarray(points_g, dtype=np.float64).reshape(-1, 3)
    cam_pts = camera.grid_to_camera(p)
    z = cam_pts[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.linalg.norm(cam_pts[:, :2] / z[:, None], axis=1)
    px = camera.project(p)
    return ((z > 0) & (r <= max_normalised_radius(camera) * 1.001)
            & (px[:, 0] >= margin_px - 0.5) & (px[:, 0] <= camera.width - 0.5 - margin_px)
            & (px[:, 1] >= margin_px - 0.5) & (px[:, 1] <= camera.height - 0.5 - margin_px))


def check_sees_grid(camera: CameraModel, corners_m: NDArray[np.float64], name: str,
                    min_tags: int = 4) -> int:
    """Raise unless at least ``min_tags`` tags lie entirely in front of and inside the image.

    Parameters
    ----------
    corners_m : ndarray, shape (T, 4, 2)
        Tag corners on the floor.

    Returns
    -------
    int
        The number of fully visible tags.
    """
    pts = np.column_stack([corners_m.reshape(-1, 2), np.zeros(corners_m.size // 2)])
    visible = int(in_image(camera, pts, margin_px=1.0).reshape(-1, 4).all(axis=1).sum())
    if visible < min_tags:
        raise SceneError(f"the {name} camera sees only {visible} whole tag(s) of the grid "
                         f"(needs {min_tags}): move or aim it at the grid")
    return visible

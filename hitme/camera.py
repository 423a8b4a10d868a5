r"""The camera model and every conversion between frames (docs/formats.md, "Conventions").

Frames
------
G
    The grid (floor): origin at vertex (0, 0), x and y along the grid lines, z up, metres.
CV
    OpenCV's camera frame: x right, y down, z forward along the optical axis.
P
    The paper's camera frame (§1.1, the tracker's output): x right, y forward (depth),
    z up, so :math:`P = (x_{cv}, z_{cv}, -y_{cv})`.

Every conversion between these frames, and between pixels and rays, is in this module.
Camera files (reading every variant, writing hitme's) are :mod:`hitme.camerafile`; the
rolling shutter's readout they may state is checked by :func:`check_readout_s` and used by
:func:`row_time_s`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.errors import InputError
from hitme.lens import PINHOLE, check_lens, project_points, undistort_points
from hitme.sphere_image import (
    RIM_POINTS,
    rim_image,
    rim_image_jacobian,
    rim_rays,
    rim_rays_with_jacobians,
)

# Rows map CV coordinates to P coordinates: P = M @ CV.
_CV_TO_P = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def cv_to_paper(points_cv: ArrayLike) -> NDArray[np.float64]:
    """Map points (or vectors) of shape ``(..., 3)`` from OpenCV's camera frame to frame P.

    Examples
    --------
    >>> cv_to_paper([1.0, 2.0, 3.0]).tolist()   # right 1, down 2, forward 3
    [1.0, 3.0, -2.0]
    """
    p = np.asarray(points_cv, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    return p @ _CV_TO_P.T


def paper_to_cv(points_p: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`cv_to_paper`.

    Examples
    --------
    >>> paper_to_cv(cv_to_paper([1.0, 2.0, 3.0])).tolist()
    [1.0, 2.0, 3.0]
    """
    p = np.asarray(points_p, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    return p @ _CV_TO_P


def pixel_offsets_paper(u_px: ArrayLike, v_px: ArrayLike,
                        principal_px: tuple[float, float]) -> tuple[NDArray[np.float64], ...]:
    """Pixel offsets from the principal point along P's image axes: ``(x', z')`` of eq. 2.

    Image rows grow downwards while z_P points up, so ``z' = c_y - v`` (eq. 4 and 8 write
    the opposite sign: erratum 10).

    Examples
    --------
    >>> [a.tolist() for a in pixel_offsets_paper([420.0], [190.0], (320.0, 240.0))]
    [[100.0], [50.0]]
    """
    cx, cy = (float(c) for c in principal_px)
    return np.asarray(u_px, dtype=np.float64) - cx, cy - np.asarray(v_px, dtype=np.float64)


@dataclass(frozen=True)
class RobotPose:
    """Where the robot's camera (frame P) sits on the grid.

    Attributes
    ----------
    position_m : ndarray, shape (3,)
        The camera centre in frame G.
    yaw_rad : float
        Heading of P's forward axis (y_P) in the floor plane, counter-clockwise from x_G.
    pitch_rad : float
        Rotation about P's x axis; positive tilts the optical axis up.
    roll_rad : float
        Rotation about P's forward axis; positive turns P's x axis down.
    """

    position_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = np.pi / 4
    pitch_rad: float = 0.0
    roll_rad: float = 0.0

    def rotation_g_from_p(self) -> NDArray[np.float64]:
        """The 3x3 matrix whose columns are P's axes expressed in G."""
        cy, sy = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        # Level camera: forward along the heading, up along z_G, right = forward x up.
        level = np.array([[sy, cy, 0.0], [-cy, sy, 0.0], [0.0, 0.0, 1.0]])
        cp, sp = np.cos(self.pitch_rad), np.sin(self.pitch_rad)
        pitch = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
        cr, sr = np.cos(self.roll_rad), np.sin(self.roll_rad)
        roll = np.array([[cr, 0.0, sr], [0.0, 1.0, 0.0], [-sr, 0.0, cr]])
        return level @ pitch @ roll

    @classmethod
    def from_rotation(cls, position_m: ArrayLike, rotation_g_from_p: ArrayLike) -> RobotPose:
        """The pose whose :meth:`rotation_g_from_p` is the given rotation.

        ``R = level(yaw) Rx(pitch) Ry(roll)``: the forward axis (column 1) is
        ``(cos p cos yaw, cos p sin yaw, sin p)`` and row 2 is ``(-cos p sin r, sin p, cos p cos r)``.

        Examples
        --------
        >>> pose = RobotPose(np.zeros(3), np.radians(30), np.radians(-5), np.radians(2))
        >>> back = RobotPose.from_rotation(pose.position_m, pose.rotation_g_from_p())
        >>> [round(float(np.degrees(a)), 9) for a in back.angles_rad()]
        [30.0, -5.0, 2.0]
        """
        R = np.asarray(rotation_g_from_p, dtype=np.float64)
        if R.shape != (3, 3):
            raise ValueError(f"rotation must have shape (3, 3), got {R.shape}")
        pitch = float(np.arcsin(np.clip(R[2, 1], -1.0, 1.0)))
        yaw = float(np.arctan2(R[1, 1], R[0, 1]))
        roll = float(np.arctan2(-R[2, 0], R[2, 2]))
        return cls(np.asarray(position_m, dtype=np.float64).copy(), yaw, pitch, roll)

    def angles_rad(self) -> tuple[float, float, float]:
        """``(yaw, pitch, roll)`` in radians."""
        return self.yaw_rad, self.pitch_rad, self.roll_rad

    def to_camera_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The OpenCV pose G -> CV of this camera: ``(rvec, tvec)`` for a camera file.

        ``X_p = R_gp^T (X_g - c)`` and ``X_cv = paper_to_cv(X_p)``, so
        ``R(G -> CV) = paper_to_cv(R_gp)^T``.
        """
        R = paper_to_cv(self.rotation_g_from_p()).T
        tvec = -R @ np.asarray(self.position_m, dtype=np.float64)
        return cv2.Rodrigues(R)[0].ravel(), tvec

    def paper_to_grid(self, points_p: ArrayLike) -> NDArray[np.float64]:
        """Map points of shape ``(..., 3)`` from frame P to frame G."""
        p = np.asarray(points_p, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        return p @ self.rotation_g_from_p().T + np.asarray(self.position_m, dtype=np.float64)

    def grid_to_paper(self, points_g: ArrayLike) -> NDArray[np.float64]:
        """Map points of shape ``(..., 3)`` from frame G to frame P."""
        p = np.asarray(points_g, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        return (p - np.asarray(self.position_m, dtype=np.float64)) @ self.rotation_g_from_p()

    def vectors_paper_to_grid(self, vectors_p: ArrayLike) -> NDArray[np.float64]:
        """Rotate vectors (velocities) of shape ``(..., 3)`` from P to G."""
        return np.asarray(vectors_p, dtype=np.float64) @ self.rotation_g_from_p().T

    def vectors_grid_to_paper(self, vectors_g: ArrayLike) -> NDArray[np.float64]:
        """Rotate vectors of shape ``(..., 3)`` from G to P."""
        return np.asarray(vectors_g, dtype=np.float64) @ self.rotation_g_from_p()


@dataclass(frozen=True)
class CameraModel:
    """An OpenCV camera: intrinsics, lens, image size, and optionally its pose on G.

    Attributes
    ----------
    camera_matrix : ndarray, shape (3, 3)
    distortion : ndarray, shape (4,), (5,), (8,), (12,) or (14,)
        The lens's coefficients: OpenCV's pinhole model ``k1, k2, p1, p2[, k3[, k4, k5,
        k6[, s1..s4[, tx, ty]]]]`` (paper eqs. 5-6), or the fisheye model's ``k1..k4``.
    width, height : int
        Image size, pixels.
    rvec, tvec : ndarray, shape (3,), optional
        Pose G -> CV: ``X_cv = R(rvec) X_g + tvec``.
    """

    camera_matrix: NDArray[np.float64]
    distortion: NDArray[np.float64]
    width: int
    height: int
    rvec: NDArray[np.float64] | None = None
    tvec: NDArray[np.float64] | None = None
    source: str | None = field(default=None, compare=False)
    """The file it was loaded from, named in errors about it."""
    rolling_shutter_readout_s: float | None = None
    """Row 0 to row H of a frame, seconds (0: global shutter; None: not stated, unknown)."""
    model: str = PINHOLE
    """The lens model, :data:`LENS_MODELS`: every projection, undistortion and Jacobian
    follows it."""

    def __post_init__(self) -> None:
        K = np.asarray(self.camera_matrix, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"camera_matrix must have shape (3, 3), got {K.shape}")
        d = check_lens(self.model, self.distortion)
        if not (np.isfinite(K).all() and np.isfinite(d).all()):
            raise ValueError("camera_matrix and distortion must be finite (no NaN or inf)")
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise ValueError(f"focal lengths must be > 0, got fx={K[0, 0]}, fy={K[1, 1]}")
        if not (int(self.width) > 0 and int(self.height) > 0):
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "camera_matrix", K)
        object.__setattr__(self, "distortion", d)
        for name in ("rvec", "tvec"):
            v = getattr(self, name)
            if v is not None:
                v = np.asarray(v, dtype=np.float64).ravel()
                if v.shape != (3,):
                    raise ValueError(f"{name} must have shape (3,), got {v.shape}")
                if not np.isfinite(v).all():
                    raise ValueError(f"{name} must be finite (no NaN or inf)")
                object.__setattr__(self, name, v)
        if self.rolling_shutter_readout_s is not None:
            object.__setattr__(self, "rolling_shutter_readout_s",
                               check_readout_s(self.rolling_shutter_readout_s))

    def check_image_size(self, width: int, height: int) -> None:
        """Refuse footage whose frames are not the size this camera was calibrated for.

        Raises
        ------
        InputError
            Naming the camera file (:attr:`source`) and both sizes.
        """
        if (int(width), int(height)) != (self.width, self.height):
            raise InputError(f"camera file is for {self.width}x{self.height} images but the video "
                             f"is {int(width)}x{int(height)}", self.source)

    def with_pose(self, rvec: ArrayLike | None, tvec: ArrayLike | None) -> CameraModel:
        """The same camera and lens at another pose."""
        return replace(self, rvec=rvec, tvec=tvec)

    @property
    def has_pose(self) -> bool:
        return self.rvec is not None and self.tvec is not None

    def rotation(self) -> NDArray[np.float64]:
        """``R`` of the pose G -> CV."""
        if not self.has_pose:
            raise InputError("camera has no pose (rvec, tvec)")
        return cv2.Rodrigues(self.rvec)[0]

    def robot_pose(self) -> RobotPose:
        """This camera's frame P on the grid (the tracker's ``run.csv`` frame) from its pose.

        Raises
        ------
        InputError
            The camera has no pose.
        """
        # R(G -> CV) = paper_to_cv(R_gp)^T, so R_gp = cv_to_paper(R(G -> CV)^T).
        centre = self.centre_g()
        centre[np.abs(centre) < 1e-12] = 0.0  # round-off of -R^T t, not a position
        return RobotPose.from_rotation(centre, cv_to_paper(self.rotation().T))

    def centre_g(self) -> NDArray[np.float64]:
        """The camera centre in frame G."""
        R = self.rotation()
        return -R.T @ self.tvec

    def grid_to_camera(self, points_g: ArrayLike) -> NDArray[np.float64]:
        """Points ``(N, 3)`` in G to OpenCV camera coordinates."""
        p = np.asarray(points_g, dtype=np.float64)
        return p @ self.rotation().T + self.tvec

    def project(self, points_g: ArrayLike) -> NDArray[np.float64]:
        """Project points ``(N, 3)`` in G to distorted pixels ``(N, 2)`` (eqs. 4-8)."""
        return self.project_with_jacobian(points_g)[0]

    def project_with_jacobian(self, points_g: ArrayLike,
                              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`project` and the pixels' derivative by the pose ``(N, 2, 6)`` (rvec, tvec)."""
        return project_points(points_g, self.rvec, self.tvec, self.camera_matrix,
                              self.distortion, self.model)

    def project_with_point_jacobian(self, points_g: ArrayLike,
                                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`project` and the pixels' derivative by the points in G ``(N, 2, 3)``."""
        px, jac = self._lens(self.grid_to_camera(points_g))
        return px, jac @ self.rotation()

    def _lens(self, normalised: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixels ``(N, 2)`` of camera-frame points ``(N, 3)`` and d pixel / d point."""
        px, jac = project_points(normalised, np.zeros(3), np.zeros(3), self.camera_matrix,
                                 self.distortion, self.model)
        return px, jac[:, :, 3:6]

    def sphere_outline_px(self, centre_cv_m: ArrayLike, radius_m: float, points: int = 64,
                          r_clamp: float | None = None) -> NDArray[np.float64]:
        """The exact outline ``(points, 2)`` of a sphere's image, in distorted pixels.

        The outline is the rim of the cone of rays tangent to the sphere (centre
        ``centre_cv_m`` in OpenCV's camera frame; :func:`hitme.sphere_image.rim_rays`, the
        first in the radial plane), projected through the full model (eqs. 4-8).
        Under perspective it is not a circle about the projected centre (erratum 13). With
        ``r_clamp``, rays beyond that normalised radius are pulled in to it (outside the image,
        where the distortion polynomial may fold back). Returns an empty ``(0, 2)`` array when
        part of the rim is behind the camera.

        Raises
        ------
        ValueError
            The camera is inside the sphere.
        """
        c = np.asarray(centre_cv_m, dtype=np.float64).reshape(3)
        d = float(np.linalg.norm(c))
        if d <= radius_m * 1.0001:
            raise ValueError("the camera is inside the sphere")
        rays = rim_rays(c[None], radius_m, count=points)[:, 0]
        if np.any(rays[:, 2] <= 1e-6):
            return np.zeros((0, 2))
        xy = rays[:, :2] / rays[:, 2:3]
        if r_clamp is not None:
            rad = np.linalg.norm(xy, axis=1, keepdims=True)
            xy = np.where(rad > r_clamp, xy * (r_clamp / np.maximum(rad, 1e-300)), xy)
        return self._lens(np.column_stack([xy, np.ones(points)]))[0]

    def sphere_image(self, centres_g: ArrayLike, radius_m: float,
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        r"""The image of spheres of ``radius_m`` at ``centres_g`` ``(M, 3)``, as a blob detector sees it.

        Returns the centres ``(M, 2)`` of the outlines the spheres project to, in distorted
        pixels (their area centroids), and their radii ``(M,)``, the outlines' smaller
        semi-axes: from the images of the sphere's rim through the full lens model
        (:mod:`hitme.sphere_image`). Through a lens without distortion the outline is an ellipse
        whose centre is not the projection of the sphere's centre: they differ by
        :math:`\sec^2\theta\tan\theta\,\alpha^2` in normalised units (:math:`\alpha =
        \arcsin(R/d)`, erratum 13), and whose minor semi-axis is :math:`f\tan\alpha /
        \cos\theta`. A lens's distortion scales the outline by its local magnification,
        differently in and across the radial plane, so neither survives it as the distorted
        image of the ellipse's centre and the undistorted axis (erratum 19): through the action
        camera's lens those miss the detected ball by 0.08 px radially and 2.8 % in radius
        (1.0 % sd over the image), this model by 0.01 px and 0.5 % (0.6 % sd). This is the
        observation model of the bounce fit; :meth:`sphere_outline_px` is the exact outline.

        Examples
        --------
        On the optical axis the image is a circle about the principal point.

        >>> K = np.array([[1000.0, 0, 320], [0, 1000.0, 240], [0, 0, 1]])
        >>> cam = CameraModel(K, np.zeros(5), 640, 480, np.zeros(3), np.zeros(3))
        >>> uv, r = cam.sphere_image(np.array([[0.0, 0.0, 5.0]]), 0.1)
        >>> uv.round(6).tolist(), round(float(r[0]), 4)
        ([[320.0, 240.0]], 20.004)
        """
        rays = rim_rays(self.grid_to_camera(centres_g), radius_m)
        return rim_image(self._lens(rays.reshape(-1, 3))[0].reshape(*rays.shape[:2], 2))

    def sphere_image_jacobian(self, centres_g: ArrayLike, radius_m: float,
                              ) -> tuple[NDArray[np.float64], ...]:
        """:meth:`sphere_image` and its derivatives with respect to the centres in G.

        Returns centres ``(M, 2)``, radii ``(M,)``, d centre / d X ``(M, 2, 3)`` and d radius /
        d X ``(M, 3)``. The rim rays are projected once, with the lens's own analytic
        Jacobian (OpenCV's, by the projected point) and the rays' own by the centre
        (:func:`~hitme.sphere_image.rim_rays_with_jacobians`); the outline's centre and
        semi-axis follow by the chain rule through the shoelace centroid and the rims'
        distances (:func:`~hitme.sphere_image.rim_image_jacobian`).
        """
        Xc = self.grid_to_camera(centres_g)
        rays, drays, drims = rim_rays_with_jacobians(Xc, radius_m)
        n, m = rays.shape[:2]
        px, dpx_dray = self._lens(rays.reshape(-1, 3))
        px, dpx_dray = px.reshape(n, m, 2), dpx_dray.reshape(n, m, 2, 3)
        dpx = dpx_dray @ drays
        dpx_turning = dpx_dray[:: RIM_POINTS // 4] @ drims
        uv, r = rim_image(px)
        duv, dr = rim_image_jacobian(px, dpx, dpx_turning)
        rot = self.rotation()
        return uv, r, duv @ rot, dr @ rot

    def undistort_to_normalised(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Distorted pixels ``(N, 2)`` to normalised image coordinates ``(N, 2)``."""
        return undistort_points(pixels, self.camera_matrix, self.distortion, self.model)

    def rays_g(self, pixels: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Back-project pixels ``(N, 2)`` to rays in G: origin ``(3,)`` and unit directions ``(N, 3)``."""
        n = self.undistort_to_normalised(pixels)
        d_cv = np.column_stack([n, np.ones(len(n))])
        d_g = d_cv @ self.rotation()
        d_g /= np.linalg.norm(d_g, axis=1, keepdims=True)
        return self.centre_g(), d_g

    def pixels_to_plane(self, pixels: ArrayLike, z_m: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Intersect the rays of pixels ``(N, 2)`` with the horizontal plane(s) ``z = z_m``.

        Returns points ``(N, 3)`` in G. This is the parallax-correct floor mapping: a ball
        centre seen at a pixel lies on the plane ``z = D/2`` at contact, not on the floor.
        """
        c, d = self.rays_g(pixels)
        z = np.broadcast_to(np.asarray(z_m, dtype=np.float64), (len(d),))
        s = (z - c[2]) / d[:, 2]
        return c + s[:, None] * d


READOUT_KEY = "rolling_shutter_readout_s"


def check_readout_s(readout_s: float, frame_interval_s: float | None = None) -> float:
    """A rolling shutter's readout time, checked: finite, >= 0, at most one frame interval.

    Raises
    ------
    ValueError
        Saying what is wrong (the caller names the file or option).

    Examples
    --------
    >>> check_readout_s(0.03, 1 / 30)
    0.03
    """
    r = float(readout_s)
    if not np.isfinite(r) or r < 0:
        raise ValueError(f"{READOUT_KEY} must be a finite number >= 0 seconds, got {readout_s!r}")
    if frame_interval_s is not None and r > frame_interval_s * (1 + 1e-9):
        raise ValueError(f"{READOUT_KEY} {r:g} s is longer than a frame ({frame_interval_s:g} s)")
    return r


def row_time_s(pts_s: ArrayLike, row_px: ArrayLike, readout_s: float,
               height: int) -> NDArray[np.float64]:
    r"""The instant row ``row_px`` of a frame was exposed (the centre of its exposure).

    The convention (docs/formats.md): a frame's PTS is the centre of row 0's
    exposure and row v (OpenCV's pixel-centre rows, 0 at the top; fractional rows allowed) is
    exposed :math:`t_v = \mathrm{PTS} + \mathrm{readout}\cdot v / H` — the readout is H line
    times, so the last row comes ``readout (H - 1) / H`` after row 0.

    Examples
    --------
    >>> float(row_time_s(1.0, 540.0, 0.03, 1080))
    1.015
    """
    return (np.asarray(pts_s, dtype=np.float64)
            + float(readout_s) * np.asarray(row_px, dtype=np.float64) / int(height))


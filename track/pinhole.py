r"""From a circle in the image to the ball's position in frame P (paper §1.1–1.2).

Frame P is the paper's camera frame: x right, y forward along the optical axis (depth), z up
(:func:`hitme.camera.cv_to_paper`). Pixels follow OpenCV: ``u`` right, ``v`` down. All lengths
are metres (the paper writes centimetres).

Three models, :class:`PositionModel`:

``pinhole`` (eqs. 2–3, the paper's model)
    With the ball's diameter :math:`d` and its image diameter :math:`d' = 2r`,

    .. math:: y = \frac{d\,f}{d'} \quad (3), \qquad
              \begin{bmatrix} x \\ z \end{bmatrix} = \frac{y}{f}
              \begin{bmatrix} x' \\ z' \end{bmatrix} \quad (2)

    where :math:`x' = u - c_x` and :math:`z' = c_y - v` are the image coordinates relative to
    the principal point (z' up) and :math:`f` the focal length in pixels (``f_x`` for x,
    ``f_y`` for z, their mean for the depth).

``paper-curves`` (§1.2.3)
    The focal length varies with the ball's image: :math:`f_y(r) = 375 - \frac{115}{256}(r-32)^2`
    for the depth and :math:`f(x') = 680\,(1 - e^{-|x'|^{0.5387}/5.5964})` for x (and the same
    for z with z'). These constants only make sense with :math:`d' = r`, the Hough *radius*,
    in eq. 3: with :math:`d = 17` cm, :math:`r = 32` px then gives :math:`y = 2.0` m, the middle
    of the 1.5–2.5 m range the curve was fitted on, and :math:`2 f_y(32) = 750` px agrees with
    the lateral focal length's plateau of 680 px; with :math:`d' = 2r` the parabola's vertex
    would sit at 1.0 m, outside the fitted range (``docs/track.md``, erratum). They describe the
    authors' 640×480 webcam and its 17 cm ball only; ``track fit-focal`` fits a user's own.

``undistorted`` (eqs. 4–8 inverted, beyond the paper)
    The circle's centre and rim points are undistorted through the full OpenCV model
    (:meth:`hitme.camera.CameraModel.undistort_to_normalised`, iterated to convergence); the
    angle :math:`\alpha` between the centre ray and the rim rays is the sphere's angular radius,
    so the range is :math:`\rho = (d/2) / \sin\alpha` along the centre ray. Exact for a sphere whatever its
    position in the image, and the paper's remark that "there is no easy inversion" (§1.2.2)
    is answered by OpenCV's iterative undistortion.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.ballistics import DEFAULT_BALL_DIAMETER_M
from hitme.camera import CameraModel, cv_to_paper, pixel_offsets_paper
from hitme.errors import InputError
from hitme.lens import FISHEYE

# The experiment's ball (§1.3, §4.1); §1.1 says 6.7 cm (docs/paper-errata.md, erratum 4): a
# parameter, whose one default lives in hitme.ballistics.


class PositionModel(enum.Enum):
    """How a circle becomes a 3-D position."""

    PINHOLE = "pinhole"
    PAPER_CURVES = "paper-curves"
    UNDISTORTED = "undistorted"


def check_lens(camera: CameraModel | None, model: PositionModel) -> None:
    """Refuse a fisheye camera for the paper's models, which read only f and the principal
    point: a fisheye's f is not a pinhole's (its image radius grows with the angle, not its
    tangent), so eqs. 2-3 would be wrong by tens of per cent off the axis.

    Raises
    ------
    InputError
        Naming the camera file and the model that honours the lens.
    """
    if camera is not None and camera.model == FISHEYE and model is not PositionModel.UNDISTORTED:
        raise InputError(f"a fisheye lens needs --position-model undistorted (the {model.value} "
                         "model reads only f and the principal point of a pinhole camera)",
                         camera.source)


@dataclass(frozen=True)
class FocalCurves:
    r"""The range-dependent focal lengths of §1.2.3, in pixels.

    :math:`f_y(r) = a_y - b_y (r - r_0)^2` (depth, with the Hough radius ``r``) and
    :math:`f(x') = a\,(1 - e^{-|x'|^{b}/c})` (lateral, with the offset ``x'`` from the image
    centre in pixels). The defaults are the paper's fitted constants.

    Examples
    --------
    >>> c = FocalCurves()
    >>> float(c.depth(32.0)), round(float(c.depth(16.0)), 1)
    (375.0, 260.0)
    >>> round(float(c.lateral(100.0)), 1)
    599.6
    """

    a_y: float = 375.0
    b_y: float = 115.0 / 256.0
    r0_px: float = 32.0
    a: float = 680.0
    b: float = 0.5387
    c: float = 5.5964

    def depth(self, r_px: ArrayLike) -> NDArray[np.float64]:
        """:math:`f_y(r)` of the Hough radius."""
        r = np.asarray(r_px, dtype=np.float64)
        return self.a_y - self.b_y * (r - self.r0_px) ** 2

    def lateral(self, offset_px: ArrayLike) -> NDArray[np.float64]:
        """:math:`f(x')` of the offset from the image centre (x or z direction)."""
        x = np.abs(np.asarray(offset_px, dtype=np.float64))
        return self.a * (1.0 - np.exp(-(x**self.b) / self.c))

    def to_dict(self) -> dict:
        return {"a_y": self.a_y, "b_y": self.b_y, "r0_px": self.r0_px,
                "a": self.a, "b": self.b, "c": self.c}


def _circles(u_px: ArrayLike, v_px: ArrayLike, r_px: ArrayLike):
    u, v, r = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (u_px, v_px, r_px))
    if not (u.ndim == v.ndim == r.ndim == 1 and len(u) == len(v) == len(r)):
        raise ValueError("u_px, v_px, r_px must be scalars or arrays of the same shape (N,)")
    if np.any(r <= 0):
        raise ValueError("radii must be > 0")
    return u, v, r


def depth_from_diameter(ball_diameter_m: float, focal_px: ArrayLike, diameter_px: ArrayLike):
    """Eq. 3: :math:`y = d f / d'`.

    Examples
    --------
    >>> round(float(depth_from_diameter(0.17, 600.0, 51.0)), 12)
    2.0
    """
    return ball_diameter_m * np.asarray(focal_px, dtype=np.float64) / np.asarray(diameter_px, float)


def position_pinhole(
    u_px: ArrayLike, v_px: ArrayLike, r_px: ArrayLike, *,
    focal_px: tuple[float, float], principal_px: tuple[float, float],
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M,
) -> NDArray[np.float64]:
    """Eqs. 2–3 with one focal length per axis: positions ``(N, 3)`` in frame P, metres.

    Parameters
    ----------
    u_px, v_px, r_px : array_like, shape (N,)
        Circle centres and radii, pixels.
    focal_px : (float, float)
        ``f_x, f_y`` in pixels.
    principal_px : (float, float)
        ``c_x, c_y`` in pixels.

    Examples
    --------
    >>> position_pinhole(420.0, 190.0, 25.5, focal_px=(600.0, 600.0),
    ...                  principal_px=(320.0, 240.0), ball_diameter_m=0.17).round(6).tolist()
    [[0.333333, 2.0, 0.166667]]
    """
    u, v, r = _circles(u_px, v_px, r_px)
    fx, fy = (float(f) for f in focal_px)
    xp, zp = pixel_offsets_paper(u, v, principal_px)
    y = depth_from_diameter(ball_diameter_m, 0.5 * (fx + fy), 2.0 * r)
    return np.column_stack([y * xp / fx, y, y * zp / fy])


def position_paper_curves(
    u_px: ArrayLike, v_px: ArrayLike, r_px: ArrayLike, *,
    principal_px: tuple[float, float], curves: FocalCurves = FocalCurves(),
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M,
) -> NDArray[np.float64]:
    """Eqs. 2–3 with the fitted focal curves of §1.2.3 (``d' = r``, see the module notes).

    Examples
    --------
    >>> position_paper_curves(320.0, 240.0, 32.0, principal_px=(320.0, 240.0)).round(9).tolist()
    [[0.0, 1.9921875, 0.0]]
    """
    u, v, r = _circles(u_px, v_px, r_px)
    y = depth_from_diameter(ball_diameter_m, curves.depth(r), r)
    xp, zp = pixel_offsets_paper(u, v, principal_px)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.where(xp == 0.0, 0.0, y * xp / curves.lateral(xp))
        z = np.where(zp == 0.0, 0.0, y * zp / curves.lateral(zp))
    return np.column_stack([x, y, z])


def position_undistorted(
    u_px: ArrayLike, v_px: ArrayLike, r_px: ArrayLike, *, camera: CameraModel,
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M, rim_points: int = 16,
) -> NDArray[np.float64]:
    """Range from the angular radius through the full camera model: positions ``(N, 3)`` in P.

    Examples
    --------
    >>> cam = CameraModel(np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]),
    ...                   np.zeros(5), 640, 480)
    >>> p = position_undistorted(320.0, 240.0, 25.5, camera=cam, ball_diameter_m=0.17)
    >>> round(float(np.linalg.norm(p)), 4)    # (d/2) / sin(atan(25.5/600))
    2.0018
    """
    u, v, r = _circles(u_px, v_px, r_px)
    phi = 2.0 * np.pi * np.arange(rim_points) / rim_points
    rim = np.stack([u[:, None] + r[:, None] * np.cos(phi), v[:, None] + r[:, None] * np.sin(phi)],
                   axis=-1)
    pts = np.concatenate([np.column_stack([u, v]), rim.reshape(-1, 2)])
    n = camera.undistort_to_normalised(pts)
    rays = np.column_stack([n, np.ones(len(n))])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    centre, rim_rays = rays[: len(u)], rays[len(u):].reshape(len(u), rim_points, 3)
    cos_alpha = np.clip(np.einsum("nk,nmk->nm", centre, rim_rays), -1.0, 1.0)
    alpha = np.arccos(cos_alpha).mean(axis=1)
    rng = 0.5 * ball_diameter_m / np.sin(alpha)
    return cv_to_paper(centre * rng[:, None])


def ray_covariance(
    position_p_m: ArrayLike, r_px: ArrayLike, focal_px: float, *, sigma_r_px: float = 1.0,
    sigma_centre_px: float = 1.0,
) -> NDArray[np.float64]:
    r"""Measurement covariances ``(N, 3, 3)`` of monocular sphere positions (beyond the paper).

    A radius error :math:`\sigma_r` scales the whole position along its ray (eq. 3:
    :math:`\delta\rho/\rho = \delta r/r`) and a centre error :math:`\sigma_c` moves it across:

    .. math:: C = (\rho\sigma_r/r)^2\,\hat u\hat u^T + (\rho\sigma_c/f)^2 (I - \hat u\hat u^T)

    The paper's constant :math:`R = \mathrm{diag}(\gamma, \delta, \gamma)` is this for a ball
    straight ahead at one range; here the depth variance grows with the fourth power of range.

    Examples
    --------
    >>> C = ray_covariance([[0.0, 2.0, 0.0]], [20.0], 500.0)[0]
    >>> np.sqrt(np.diag(C)).round(4).tolist()   # 2 m * 1/20 along y, 2 m * 1/500 across
    [0.004, 0.1, 0.004]
    """
    p = np.atleast_2d(np.asarray(position_p_m, dtype=np.float64))
    r = np.atleast_1d(np.asarray(r_px, dtype=np.float64))
    if p.shape != (len(r), 3):
        raise ValueError(f"position_p_m must have shape ({len(r)}, 3), got {p.shape}")
    rho = np.linalg.norm(p, axis=1)
    u = p / rho[:, None]
    uu = u[:, :, None] * u[:, None, :]
    along = (rho * sigma_r_px / r) ** 2
    across = (rho * sigma_centre_px / focal_px) ** 2
    return along[:, None, None] * uu + across[:, None, None] * (np.eye(3) - uu)


def ball_positions(
    u_px: ArrayLike, v_px: ArrayLike, r_px: ArrayLike, *, model: PositionModel,
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M, camera: CameraModel | None = None,
    focal_px: tuple[float, float] | None = None, principal_px: tuple[float, float] | None = None,
    curves: FocalCurves = FocalCurves(),
) -> NDArray[np.float64]:
    """Positions ``(N, 3)`` in frame P from circles by the chosen model.

    ``focal_px`` and ``principal_px`` default to the camera matrix when a camera is given;
    ``undistorted`` needs the camera.
    """
    if not ball_diameter_m > 0:
        raise ValueError(f"ball_diameter_m must be > 0, got {ball_diameter_m}")
    check_lens(camera, model)
    if camera is not None:
        k = camera.camera_matrix
        focal_px = focal_px or (float(k[0, 0]), float(k[1, 1]))
        principal_px = principal_px or (float(k[0, 2]), float(k[1, 2]))
    if model is PositionModel.UNDISTORTED:
        if camera is None:
            raise ValueError("the undistorted model needs a camera file")
        return position_undistorted(u_px, v_px, r_px, camera=camera, ball_diameter_m=ball_diameter_m)
    if principal_px is None:
        raise ValueError("need the principal point (a camera file or the image centre)")
    if model is PositionModel.PAPER_CURVES:
        return position_paper_curves(u_px, v_px, r_px, principal_px=principal_px, curves=curves,
                                     ball_diameter_m=ball_diameter_m)
    if focal_px is None:
        raise ValueError("the pinhole model needs a focal length (a camera file or --focal-px)")
    return position_pinhole(u_px, v_px, r_px, focal_px=focal_px, principal_px=principal_px,
                            ball_diameter_m=ball_diameter_m)

r"""Rendering shared by both cameras: pixel rays, the shaded ball, its shadow, noise.

A :class:`View` holds everything static about one camera: the undistorted ray of every pixel
(computed once with ``cv2.undistortPointsIter``), the floor point each pixel sees, the
background colour (unlit) and the lighting gain. A frame is the static background with the
ball composited into a small region only:

- **Ball.** The ball is ray-cast exactly. A pixel whose whole footprint lies inside the
  silhouette cone is shaded once at its centre with coverage 1; a pixel wholly outside is
  skipped; a boundary pixel is ray-cast at ``s x s`` sub-samples (their rays by bilinear
  interpolation of the per-pixel rays, error < 1e-3 px) and its coverage is the fraction that
  hit — the same coverage as supersampling every pixel. Hits are shaded (ambient + Lambert +
  Blinn-Phong specular) with the scene's light. The rendered silhouette is thus the exact
  perspective-and-distortion silhouette up to the sampling.
- **Motion blur.** The ball region is rendered at ``blur_samples`` instants spread evenly over
  the exposure ``[t - T/2, t + T/2]`` and averaged (the frame time is mid-exposure).
- **Shadow.** Under a distant light along ``L``, a floor point ``Q`` is shadowed when the
  line ``Q + tL`` passes within the ball's radius of its centre; the edge is softened over a
  penumbra that grows with the ball's height (an area light of about 0.1 rad).
- **Sensor.** A lighting gradient and vignetting (a static gain), then Gaussian read noise of
  ``noise_sigma`` plus shot noise of variance ``shot_noise`` x signal, then 8-bit rounding.

Silhouette geometry (:func:`sphere_silhouette_px`). The silhouette of a sphere of radius r
with centre C (camera frame) is the cone of rays at angle :math:`\alpha = \arcsin(r/|C|)`
around :math:`\hat C`; its image is an ellipse before distortion, and its centre is **not**
the projection of C: perspective moves it outward by about
:math:`f \tan\theta \sin^2\alpha / \cos^2\theta` (θ the off-axis angle of C). The exactness
tests compare the rendered centroid with the centroid of this exact (distorted) silhouette.
The outline is :meth:`hitme.camera.CameraModel.sphere_outline_px` (one home); the ball
itself is ray-cast pixel by pixel and never uses the bounce fit's observation model
(:meth:`hitme.camera.CameraModel.sphere_image`, the outline's centroid and smaller
semi-axis from 12 of its rays): the rendered footage is the independent oracle that model
is tested against.
"""

# Geometry keeps its symbols (R, C, L, A: rotation, centre, light, affine), as camera.py does.
# ruff: noqa: N803, N806

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.camera import CameraModel
from simulate.cameras import normalised_rays, pixel_grid
from simulate.config import CameraConfig

AMBIENT = 0.35
SHININESS = 40.0
SHADOW_STRENGTH = 0.45
PENUMBRA_RAD = 0.1


@dataclass(frozen=True)
class View:
    """One camera's static rendering data.

    Attributes
    ----------
    camera : CameraModel
    rays_padded : ndarray, shape (H + 2, W + 2, 2)
        Normalised undistorted coordinates of pixel centres ``(i, j)`` at ``[j + 1, i + 1]``,
        one pixel of padding around the image (for sub-sample interpolation at the border).
    floor_xy : ndarray, shape (H, W, 2)
        Floor point (frame G, z = 0) seen by each pixel centre; NaN where the pixel does not
        see the floor.
    base : ndarray, shape (H, W, 3), float32
        Background colour before lighting (BGR, 0..255).
    gain : ndarray, shape (H, W), float32
        Lighting gradient and vignetting.
    r_valid : float
        Largest normalised radius of any pixel's ray (distortion is monotonic below it).
    background : ndarray, shape (H, W, 3), float32
        The static frame without the ball, ``base * gain`` (before noise); read-only.
    """

    camera: CameraModel
    rays_padded: NDArray[np.float64]
    floor_xy: NDArray[np.float32]
    base: NDArray[np.float32]
    gain: NDArray[np.float32]
    r_valid: float
    background: NDArray[np.float32]


def pixel_rays(camera: CameraModel) -> NDArray[np.float64]:
    """Normalised rays of every pixel centre with one pixel of padding, ``(H + 2, W + 2, 2)``."""
    pix = pixel_grid(camera.width + 2, camera.height + 2) - 1.0
    return normalised_rays(camera, pix)


def floor_points(camera: CameraModel, rays: NDArray[np.float64]) -> NDArray[np.float64]:
    """Floor points ``(..., 2)`` where rays ``(..., 2)`` (normalised) meet z = 0; NaN if never."""
    R = camera.rotation()
    c = camera.centre_g()
    d_cv = np.concatenate([rays, np.ones(rays.shape[:-1] + (1,))], axis=-1)
    d_g = d_cv @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -c[2] / d_g[..., 2]
    s = np.where(s > 0, s, np.nan)
    return c[:2] + s[..., None] * d_g[..., :2]


def lighting_gain(cam: CameraConfig, seed_angle: float = 0.6) -> NDArray[np.float32]:
    """A static gain: a linear gradient across the image and a cos^4-like vignetting."""
    h, w = cam.height, cam.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    un = (u - (w - 1) / 2) / (w / 2)
    vn = (v - (h - 1) / 2) / (h / 2)
    grad = 1.0 + cam.lighting_gradient * (np.cos(seed_angle) * un + np.sin(seed_angle) * vn) / 2
    vig = 1.0 - cam.vignetting * (un**2 + vn**2) / 2
    return (grad * vig).astype(np.float32)


def supersample_view(rays_padded: NDArray, x0: int, y0: int, x1: int, y1: int,
                     s: int) -> NDArray[np.float64]:
    """Rays ``(h*s, w*s, 2)`` of the ``s x s`` sub-samples of pixels ``[x0, x1) x [y0, y1)``."""
    crop = rays_padded[y0:y1 + 2, x0:x1 + 2]
    if s == 1:
        return crop[1:-1, 1:-1]
    h2, w2 = crop.shape[:2]
    # cv2.resize samples source (k + 0.5) / s - 0.5: exactly the sub-sample positions.
    fine = cv2.resize(crop, (w2 * s, h2 * s), interpolation=cv2.INTER_LINEAR)
    return fine[s:-s, s:-s]


def sphere_silhouette_px(camera: CameraModel, centre_g: NDArray, radius_m: float,
                         n: int = 720, r_clamp: float | None = None) -> NDArray[np.float64]:
    """The exact silhouette outline of a sphere in distorted pixels, ``(n, 2)``.

    Returns an empty array when part of the sphere is behind the camera. With ``r_clamp``,
    outline rays beyond that normalised radius are pulled in to it (they lie outside the
    image, where the distortion polynomial may fold back).
    """
    C = camera.grid_to_camera(np.asarray(centre_g, dtype=np.float64).reshape(1, 3))[0]
    if np.linalg.norm(C) <= radius_m * 1.0001:
        return np.zeros((0, 2))
    return camera.sphere_outline_px(C, radius_m, n, r_clamp)


@dataclass(frozen=True)
class BallLook:
    """How the ball is drawn."""

    radius_m: float
    colour_bgr: tuple[int, int, int]
    light_g: NDArray[np.float64]
    shading: bool = True
    specular: float = 0.35


def _roi_of(view: View, centres_g: NDArray, radius: float) -> tuple[int, int, int, int] | None:
    boxes = []
    full = (np.array([-0.5, -0.5]), np.array([view.camera.width, view.camera.height]) - 0.5)
    for c in centres_g:
        poly = sphere_silhouette_px(view.camera, c, radius, n=64, r_clamp=view.r_valid)
        if len(poly):
            boxes.append((poly.min(axis=0), poly.max(axis=0)))
            continue
        C = view.camera.grid_to_camera(np.asarray(c, dtype=np.float64).reshape(1, 3))[0]
        if np.linalg.norm(C) > radius and C[2] > -radius:
            # Part of the ball is behind the camera's plane: its outline has no image, but
            # what is in front may still be seen; ray-cast the whole image.
            boxes.append(full)
    if not boxes:
        return None
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    # The 64-gon is inscribed in the outline: pad for it and for the pixel footprint.
    pad = 2.0 + 0.002 * (hi - lo).max()
    x0, y0 = np.floor(lo - pad).astype(int)
    x1, y1 = np.ceil(hi + pad).astype(int) + 1
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, view.camera.width), min(y1, view.camera.height)
    if x1 <= x0 or y1 <= y0:
        return None
    return int(x0), int(y0), int(x1), int(y1)


def _shade_ball(rays: NDArray, C: NDArray, look: BallLook, light_cv: NDArray,
                force_hit: bool = False):
    """Colour ``(..., 3)`` (0 where missed) and hit mask ``(...)`` of rays ``(..., 2)``.

    ``C`` is the centre (camera frame), ``(3,)`` or one per ray, broadcastable to ``(..., 3)``
    (a rolling shutter's rows each see the ball at their own time).
    """
    x, y = rays[..., 0], rays[..., 1]
    dd = x * x + y * y + 1.0
    b = x * C[..., 0] + y * C[..., 1] + C[..., 2]
    cc = (C @ C if C.ndim == 1 else np.sum(C * C, axis=-1)) - look.radius_m**2
    disc = b * b - dd * cc
    if force_hit:
        disc = np.maximum(disc, 0.0)
    hit = disc >= 0 if force_hit else (disc > 0) & (b > 0)  # b > 0: in front of the camera
    colour = np.zeros(rays.shape[:-1] + (3,))
    if not hit.any():
        return colour, hit
    t = (b[hit] - np.sqrt(disc[hit])) / dd[hit]
    P = np.stack([x[hit] * t, y[hit] * t, t], axis=-1)
    albedo = np.asarray(look.colour_bgr, dtype=np.float64)
    if look.shading:
        C_hit = C if C.ndim == 1 else np.broadcast_to(C, rays.shape[:-1] + (3,))[hit]
        nrm = (P - C_hit) / look.radius_m
        lam = np.clip(nrm @ light_cv, 0.0, None)
        col = albedo * (AMBIENT + (1 - AMBIENT) * lam)[:, None]
        if look.specular > 0:
            v = -P / np.linalg.norm(P, axis=1, keepdims=True)
            h = v + light_cv
            h /= np.linalg.norm(h, axis=1, keepdims=True)
            spec = np.clip((nrm * h).sum(axis=1), 0.0, None) ** SHININESS
            col = col + 255.0 * look.specular * spec[:, None]
    else:
        col = np.broadcast_to(albedo, (len(t), 3))
    colour[hit] = col
    return colour, hit


@dataclass(frozen=True)
class Sphere:
    """A shaded sphere to composite: its look, its centres over the exposure, its shadow.

    ``centres_g`` ``(S, 3)`` are its centres at the exposure's instants when it exists, of
    ``n_instants`` in all (fewer: it appears or vanishes during the exposure and is that much
    transparent). ``shadow_centre_g`` (or None: no shadow) is its centre at the frame time.
    """

    look: BallLook
    centres_g: NDArray[np.float64]
    n_instants: int
    shadow_centre_g: NDArray[np.float64] | None = None


def spheres_roi(view: View, spheres: list[Sphere]) -> tuple[int, int, int, int] | None:
    """The pixel region ``(x0, y0, x1, y1)`` the spheres and their shadows touch, or None."""
    roi = None
    for sph in spheres:
        roi = _union(roi, _roi_of(view, sph.centres_g, sph.look.radius_m))
        if sph.shadow_centre_g is not None:
            roi = _union(roi, _shadow_roi(view, sph.shadow_centre_g, sph.look))
    return roi


def composite_spheres(view: View, roi: tuple[int, int, int, int], spheres: list[Sphere],
                      supersample: int) -> NDArray[np.float32]:
    """The region ``roi``'s colour ``(y1 - y0, x1 - x0, 3)`` with the spheres composited
    (far to near, by their mean distance to the camera) and their shadows, before noise."""
    x0, y0, x1, y1 = roi
    acc = view.base[y0:y1, x0:x1].astype(np.float64)
    for sph in spheres:
        if sph.shadow_centre_g is not None and _shadow_roi(view, sph.shadow_centre_g,
                                                           sph.look) is not None:
            acc = acc * _shadow_factor(view.floor_xy[y0:y1, x0:x1], sph.shadow_centre_g,
                                       sph.look)[..., None]
    eye = view.camera.centre_g()
    order = sorted(spheres, key=lambda sp: -float(np.linalg.norm(sp.centres_g.mean(axis=0) - eye)))
    for sph in order:
        colour, alpha = _ball_layer(view, roi, sph.centres_g, sph.look, supersample)
        weight = len(sph.centres_g) / sph.n_instants
        acc = weight * colour + (1 - weight * alpha)[..., None] * acc
    patch = acc * view.gain[y0:y1, x0:x1, None]
    return patch.astype(np.float32)


def render_spheres(view: View, spheres: list[Sphere], supersample: int):
    """Composite spheres (far to near, by their mean distance to the camera) on the view.

    Returns
    -------
    roi : tuple (x0, y0, x1, y1) or None
        The pixel region changed, or None when nothing is in the image.
    patch : ndarray, shape (y1 - y0, x1 - x0, 3), float32
        The region's final colour before noise.
    """
    roi = spheres_roi(view, spheres)
    if roi is None:
        return None, None
    return roi, composite_spheres(view, roi, spheres, supersample)


def render_ball(view: View, centres_g: NDArray, look: BallLook, supersample: int,
                shadow: bool, shadow_centre_g: NDArray | None = None,
                n_instants: int | None = None):
    """Composite the ball (blurred over the instants ``centres_g`` ``(S, 3)``) on the view.

    ``n_instants`` (default ``S``) is the number of instants of the exposure; when larger than
    ``S`` the ball exists only during part of it (it appears or is picked up) and is
    correspondingly transparent. Returns ``(roi, patch)`` as :func:`render_spheres`.
    """
    centres = np.asarray(centres_g, dtype=np.float64).reshape(-1, 3)
    sph = Sphere(look, centres, len(centres) if n_instants is None else n_instants,
                 shadow_centre_g if shadow else None)
    return render_spheres(view, [sph], supersample)


def _subsample_rays(rays_padded: NDArray, i: NDArray, j: NDArray, s: int) -> NDArray:
    """Bilinear rays ``(N, s*s, 2)`` of the sub-samples of pixels ``(i, j)`` (column, row)."""
    offs = (np.arange(s) + 0.5) / s - 0.5
    ox, oy = np.meshgrid(offs, offs)
    u = i[:, None] + 1 + ox.ravel()[None, :]
    v = j[:, None] + 1 + oy.ravel()[None, :]
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = (u - u0)[..., None], (v - v0)[..., None]
    r = rays_padded
    return ((1 - fv) * ((1 - fu) * r[v0, u0] + fu * r[v0, u0 + 1])
            + fv * ((1 - fu) * r[v0 + 1, u0] + fu * r[v0 + 1, u0 + 1]))


def roi_rays(view: View, roi: tuple[int, int, int, int]):
    """A region's pixel rays: the largest spacing between neighbouring rays (normalised plane),
    the rays ``(h, w, 2)``, their unit directions ``(h, w, 3)`` and pixel rows and columns."""
    x0, y0, x1, y1 = roi
    crop = view.rays_padded[y0:y1 + 2, x0:x1 + 2]
    step = max(float(np.nanmax(np.linalg.norm(np.diff(crop, axis=0), axis=-1))),
               float(np.nanmax(np.linalg.norm(np.diff(crop, axis=1), axis=-1))))
    pix = crop[1:-1, 1:-1]
    dirs = np.concatenate([pix, np.ones(pix.shape[:-1] + (1,))], axis=-1)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    jj, ii = np.mgrid[y0:y1, x0:x1]
    return step, pix, dirs, jj, ii


def _ball_layer(view: View, roi, centres: NDArray, look: BallLook, s: int):
    """Mean colour ``(h, w, 3)`` and coverage ``(h, w)`` of the ball over the instants.

    Pixels whose whole footprint is inside the silhouette cone are shaded once at their
    centre with coverage 1; pixels wholly outside are skipped; only the boundary pixels are
    ray-cast with ``s x s`` sub-samples. The footprint test uses the largest ray spacing in
    the region (angles between rays never exceed their normalised-plane distance).
    """
    step, pix, dirs, jj, ii = roi_rays(view, roi)
    h, w = pix.shape[:2]
    R = view.camera.rotation()
    light_cv = R @ look.light_g
    colour = np.zeros((h, w, 3))
    alpha = np.zeros((h, w))
    for c in centres:
        C = R @ c + view.camera.tvec
        dist = np.linalg.norm(C)
        cone = np.arcsin(min(look.radius_m / dist, 1.0))
        theta = np.arccos(np.clip(dirs @ (C / dist), -1.0, 1.0))
        full = theta < cone - step
        edge = (theta <= cone + step) & ~full
        if full.any():
            col, _ = _shade_ball(pix[full], C, look, light_cv, force_hit=True)
            colour[full] += col
            alpha[full] += 1.0
        if edge.any():
            sub = _subsample_rays(view.rays_padded, ii[edge], jj[edge], s)
            col, hit = _shade_ball(sub, C, look, light_cv)
            colour[edge] += col.mean(axis=1)
            alpha[edge] += hit.mean(axis=1)
    return colour / len(centres), alpha / len(centres)


def _union(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])


def _penumbra(height_m):
    return 0.005 + PENUMBRA_RAD * np.maximum(height_m, 0.0)


def _shadow_roi(view: View, centre_g: NDArray, look: BallLook):
    L = look.light_g
    c = np.asarray(centre_g, dtype=np.float64)
    foot = c - c[2] / L[2] * L
    reach = look.radius_m / L[2] + 2 * _penumbra(c[2])
    ring = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 16,
                                                                  endpoint=False)])
    pts = np.column_stack([foot[:2] + reach * ring, np.zeros(16)])
    if np.any(view.camera.grid_to_camera(pts)[:, 2] <= 0.05):
        return None
    px = view.camera.project(pts)
    lo, hi = px.min(axis=0), px.max(axis=0)
    x0, y0 = np.floor(lo).astype(int) - 1
    x1, y1 = np.ceil(hi).astype(int) + 2
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, view.camera.width), min(y1, view.camera.height)
    if x1 <= x0 or y1 <= y0:
        return None
    return int(x0), int(y0), int(x1), int(y1)


def _shadow_factor(floor_xy: NDArray, centre_g: NDArray, look: BallLook) -> NDArray:
    """Multiplicative shadow on floor points ``(h, w, 2)`` (1 where unshadowed or not floor).

    ``centre_g`` is ``(3,)``, or ``(h, 1, 3)``: one centre per row (a rolling shutter).
    """
    L = look.light_g
    c = np.asarray(centre_g, dtype=np.float64)
    wx = c[..., 0] - floor_xy[..., 0]
    wy = c[..., 1] - floor_xy[..., 1]
    wz = c[..., 2]
    along = wx * L[0] + wy * L[1] + wz * L[2]
    dist = np.sqrt(np.maximum(wx**2 + wy**2 + wz**2 - along**2, 0.0))
    pen = _penumbra(c[..., 2])
    edge = np.clip((look.radius_m + pen - dist) / (2 * pen), 0.0, 1.0)
    edge = edge * edge * (3 - 2 * edge)
    out = 1.0 - SHADOW_STRENGTH * edge
    return np.where(np.isnan(out), 1.0, out)


def add_noise(image: NDArray[np.float32], cam: CameraConfig,
              rng: np.random.Generator) -> NDArray[np.uint8]:
    """Sensor noise (read + shot, independent per pixel and frame) and 8-bit rounding."""
    if cam.noise_sigma > 0 or cam.shot_noise > 0:
        out = rng.standard_normal(image.shape, dtype=np.float32)
        if cam.shot_noise > 0:
            sd = np.sqrt(cam.noise_sigma**2 + cam.shot_noise * np.clip(image, 0, None))
            out *= sd
        else:
            out *= np.float32(cam.noise_sigma)
        out += image
    else:
        out = image.copy()
    out += np.float32(0.5)
    np.clip(out, 0.0, 255.0, out=out)
    return out.astype(np.uint8)


def make_view(camera: CameraModel, base: NDArray[np.float32], gain: NDArray[np.float32],
              rays_padded: NDArray[np.float64], floor_xy: NDArray) -> View:
    """Assemble a :class:`View` (``r_valid`` from the rays)."""
    r = np.linalg.norm(rays_padded.reshape(-1, 2), axis=1)
    base = base.astype(np.float32)
    gain = gain.astype(np.float32)
    background = base * gain[..., None]
    background.setflags(write=False)
    return View(camera, rays_padded, floor_xy.astype(np.float32), base, gain,
                float(np.nanmax(r)) * 1.02, background)

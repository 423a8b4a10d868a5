"""The overhead camera's static view: the printed floor grid seen through the lens.

The floor is texture-mapped: every pixel's undistorted ray (:mod:`simulate.render`) is
intersected with the floor once, giving ``s x s`` floor points per pixel; the floor texture
is sampled there with ``cv2.remap`` (bilinear) and the samples are averaged per pixel
(``cv2.resize`` with ``INTER_AREA`` over whole blocks is their exact mean). Done once per
experiment, in strips of rows to bound memory; frames then only touch the ball's region.

The texture is the floor as ``grid render`` prints it (:func:`grid.floor.floor_texture`):
paper colour, grid lines, the same tag images. Around the paper the room's floor is a plain
grey.
"""

# Geometry keeps its symbols (R, C, L, A: rotation, centre, light, affine), as camera.py does.
# ruff: noqa: N803, N806

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.camera import CameraModel
from hitme.gridfile import GridSpec
from simulate.config import CameraConfig
from simulate.render import View, floor_points, lighting_gain, make_view, pixel_rays

ROOM_FLOOR_BGR = (96, 104, 110)
STRIP_ROWS = 48
MAX_TEXTURE_PX = 2400


@dataclass(frozen=True)
class FloorTexture:
    """A floor image and the affine map from floor points to its pixels.

    ``uv = xy @ A[:, :2].T + A[:, 2]`` gives the texture pixel (column, row; OpenCV pixel
    convention) of the floor point ``xy`` (frame G, metres).
    """

    image: NDArray[np.uint8]
    affine: NDArray[np.float64]
    px_per_m: float


def grid_texture(spec: GridSpec, px_per_m: float) -> FloorTexture:
    """The printed floor of ``spec`` from :func:`grid.floor.floor_texture` (RGB made BGR).

    Its convention: ``u = x p - 0.5``, ``v = (L - y) p - 0.5`` (OpenCV pixel convention), each
    pixel the exact area average of the print.
    """
    from grid.floor import floor_texture

    rgb, ppm = floor_texture(spec, px_per_m)
    affine = np.array([[ppm, 0.0, -0.5], [0.0, -ppm, spec.size_m * ppm - 0.5]])
    return FloorTexture(np.ascontiguousarray(rgb[..., ::-1]), affine, float(ppm))


def footprint_px_per_m(camera: CameraModel, floor_xy: NDArray) -> float:
    """The finest floor resolution of the view: image pixels per floor metre, at most."""
    d = np.linalg.norm(np.diff(floor_xy, axis=1), axis=-1)
    d = d[np.isfinite(d) & (d > 0)]
    return float(1.0 / d.min()) if d.size else 1.0


def render_floor(camera: CameraModel, rays_padded: NDArray, texture: FloorTexture,
                 samples: int) -> NDArray[np.float32]:
    """The floor as the camera sees it, ``(H, W, 3)`` float32, ``samples^2`` rays per pixel."""
    h, w = camera.height, camera.width
    out = np.empty((h, w, 3), np.float32)
    A = texture.affine
    s = samples
    for y0 in range(0, h, STRIP_ROWS):
        y1 = min(y0 + STRIP_ROWS, h)
        crop = rays_padded[y0:y1 + 2]
        fine = cv2.resize(crop, (crop.shape[1] * s, crop.shape[0] * s),
                          interpolation=cv2.INTER_LINEAR)[s:-s, s:-s]
        xy = floor_points(camera, fine)
        u = (xy[..., 0] * A[0, 0] + xy[..., 1] * A[0, 1] + A[0, 2]).astype(np.float32)
        v = (xy[..., 0] * A[1, 0] + xy[..., 1] * A[1, 1] + A[1, 2]).astype(np.float32)
        bad = ~np.isfinite(u) | ~np.isfinite(v)
        u[bad], v[bad] = -1e6, -1e6
        strip = cv2.remap(texture.image, u, v, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=ROOM_FLOOR_BGR)
        strip = strip.astype(np.float32)
        if s > 1:
            strip = cv2.resize(strip, (w, y1 - y0), interpolation=cv2.INTER_AREA)
        out[y0:y1] = strip
    return out


def overhead_view(camera: CameraModel, cam_cfg: CameraConfig, spec: GridSpec,
                  px_per_m: float = 0.0) -> View:
    """Build the overhead camera's static view of the floor grid.

    ``px_per_m`` is the texture resolution; 0 chooses one texel per sub-sample at the finest
    footprint (the texture is area-antialiased, so its bilinear reconstruction keeps every
    edge where it is printed).
    """
    rays = pixel_rays(camera)
    floor_xy = floor_points(camera, rays[1:-1, 1:-1])
    s = cam_cfg.supersample
    if px_per_m <= 0:
        px_per_m = 1.0 * s * footprint_px_per_m(camera, floor_xy)
        # Bound the texture (and the memory grid.floor needs to paint it).
        px_per_m = min(px_per_m, MAX_TEXTURE_PX / spec.size_m)
    texture = grid_texture(spec, px_per_m)
    base = render_floor(camera, rays, texture, s)
    return make_view(camera, base, lighting_gain(cam_cfg), rays, floor_xy)

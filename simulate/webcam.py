"""The webcam's static view: the room seen from the robot's vertex.

The robot's camera sits on the origin vertex looking into the grid. It sees the floor (the
printed grid, then the room's floor), the walls of a square room of half-side
``room_half_m`` centred on the grid, the ceiling, and objects: ``clutter`` boxes and posters
in assorted colours and ``distractors`` yellow things (a yellow box, a yellow disc on a wall, a
yellow poster) for the colour-based detector to reject. Objects stand outside the grid so the
ball is always in front of them. Every pixel is ray-cast once with ``2 x 2`` sub-samples;
surfaces are shaded by the scene's light (Lambert, with ambient).
"""

# Geometry keeps its symbols (R, L: rotation, light), as camera.py does.
# ruff: noqa: N803, N806

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.camera import CameraModel
from hitme.gridfile import GridSpec
from simulate.config import SceneConfig
from simulate.overhead import ROOM_FLOOR_BGR, FloorTexture, grid_texture
from simulate.render import View, floor_points, lighting_gain, make_view, pixel_rays

WALL_BGR = (180, 190, 200)
CEILING_BGR = (225, 228, 230)
ROOM_HEIGHT_M = 2.6
SAMPLES = 2
TEXTURE_PX_PER_M = 300.0
YELLOWS = ((10, 200, 235), (40, 225, 250), (0, 180, 210))


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``lo`` .. ``hi`` (frame G) of one colour."""

    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    colour_bgr: tuple[int, int, int]


@dataclass(frozen=True)
class WallPatch:
    """A flat rectangle or disc on a wall: ``axis`` 0 (wall x = const) or 1 (y = const)."""

    axis: int
    at_m: float
    centre: tuple[float, float]
    """(horizontal coordinate along the wall, height)."""
    size: tuple[float, float]
    colour_bgr: tuple[int, int, int]
    disc: bool = False


@dataclass(frozen=True)
class Room:
    """The room: walls at ``x, y = lo`` and ``hi``, floor z = 0, ceiling, and its objects."""

    lo: float
    hi: float
    boxes: tuple[Box, ...]
    patches: tuple[WallPatch, ...]


def make_room(cfg: SceneConfig) -> Room:
    """Place the room's objects (deterministic given the seed)."""
    rng = np.random.default_rng([cfg.seed, 7])
    L = cfg.grid.size_m
    half = cfg.webcam.room_half_m
    lo, hi = L / 2 - half, L / 2 + half
    boxes: list[Box] = []
    patches: list[WallPatch] = []
    n = cfg.webcam.clutter + cfg.webcam.distractors
    yaw = np.radians(cfg.webcam.yaw_deg)
    half_fov = np.arctan(cfg.webcam.width / 2 / cfg.webcam.focal_px)
    origin = np.asarray(cfg.webcam.position_m, dtype=np.float64)
    for k in range(n):
        yellow = k >= cfg.webcam.clutter
        colour = (YELLOWS[k % len(YELLOWS)] if yellow
                  else tuple(int(c) for c in rng.integers(20, 200, 3)))
        # Objects go where the webcam looks: a bearing inside its field of view.
        bearing = yaw + rng.uniform(-0.85, 0.85) * half_fov
        u = np.array([np.cos(bearing), np.sin(bearing)])
        if (yellow and k % 2 == 0) or (not yellow and k % 3 == 2):
            # A poster (a disc when yellow) where the bearing meets a far wall.
            with np.errstate(divide="ignore"):
                t_wall = np.where(u > 1e-9, (hi - origin) / u, np.inf)
            axis = int(np.argmin(t_wall))
            along = float(origin[1 - axis] + t_wall[axis] * u[1 - axis])
            size = (rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.8))
            height = rng.uniform(1.6, 2.1) if yellow else rng.uniform(0.4, 1.6)
            patches.append(WallPatch(axis, hi, (along, height), size, colour, disc=yellow))
            continue
        # A box on the floor beyond the grid.
        side = np.array([rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.9)])
        with np.errstate(divide="ignore"):
            leave = float(np.min(np.where(u > 1e-9, (L - origin) / u, np.inf)))
        room_exit = float(np.min(np.where(u > 1e-9, (hi - origin) / u, np.inf)))
        dist = min(leave + 0.5 + rng.uniform(0, 1.5), room_exit - 0.8)
        xy = origin + dist * u - side[:2] / 2
        boxes.append(Box(np.array([*xy, 0.0]), np.array([*xy, 0.0]) + side, colour))
    return Room(lo, hi, tuple(boxes), tuple(patches))


def _shade(normal: NDArray, light: NDArray) -> float:
    return 0.55 + 0.45 * max(0.0, float(normal @ light))


def _sample(texture: FloorTexture, xy: NDArray) -> NDArray[np.float32]:
    """Bilinear texture colour ``(N, 3)`` at floor points ``(N, 2)``."""
    A = texture.affine
    uv = (xy @ A[:, :2].T + A[:, 2]).astype(np.float32)
    n = len(uv)
    cols = 1024
    rows = -(-n // cols)
    padded = np.full((rows * cols, 2), -1e6, np.float32)
    padded[:n] = uv
    padded = padded.reshape(rows, cols, 2)
    c = cv2.remap(texture.image, padded[..., 0], padded[..., 1], cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_CONSTANT, borderValue=ROOM_FLOOR_BGR)
    return c.reshape(-1, 3)[:n].astype(np.float32)


def cast_room(origin: NDArray, d: NDArray, room: Room, texture: FloorTexture,
              light: NDArray) -> NDArray[np.float32]:
    """Colour ``(N, 3)`` seen along rays from ``origin`` with directions ``d`` ``(N, 3)``."""
    n = len(d)
    t_best = np.full(n, np.inf)
    colour = np.zeros((n, 3), np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
    # Floor and ceiling.
    for z, is_floor in ((0.0, True), (ROOM_HEIGHT_M, False)):
        t = (z - origin[2]) * inv[:, 2]
        sel = (t > 1e-6) & (t < t_best)
        t_best[sel] = t[sel]
        if is_floor and sel.any():
            p = origin[:2] + t[sel, None] * d[sel, :2]
            colour[sel] = _sample(texture, p) * _shade(np.array([0, 0, 1.0]), light)
        else:
            colour[sel] = np.asarray(CEILING_BGR, np.float32)
    # Walls, with their patches.
    for axis in (0, 1):
        for at in (room.lo, room.hi):
            t = (at - origin[axis]) * inv[:, axis]
            sel = (t > 1e-6) & (t < t_best)
            t_best[sel] = t[sel]
            normal = np.zeros(3)
            normal[axis] = 1.0 if at == room.lo else -1.0
            p = origin + t[sel, None] * d[sel]
            col = np.broadcast_to(np.asarray(WALL_BGR, np.float32), (len(p), 3)).copy()
            for patch in room.patches:
                if patch.axis != axis or patch.at_m != at:
                    continue
                a = p[:, 1 - axis] - patch.centre[0]
                b = p[:, 2] - patch.centre[1]
                if patch.disc:
                    inside = (a / (patch.size[0] / 2)) ** 2 + (b / (patch.size[0] / 2)) ** 2 <= 1
                else:
                    inside = (np.abs(a) <= patch.size[0] / 2) & (np.abs(b) <= patch.size[1] / 2)
                col[inside] = patch.colour_bgr
            colour[sel] = col * _shade(normal, light)
    # Boxes (slab method), each face shaded by its normal.
    for box in room.boxes:
        t0 = (box.lo - origin) * inv
        t1 = (box.hi - origin) * inv
        tmin = np.minimum(t0, t1)
        tmax = np.maximum(t0, t1)
        t_in = np.nanmax(tmin, axis=1)
        t_out = np.nanmin(tmax, axis=1)
        face = np.nanargmax(tmin, axis=1)
        sel = (t_in <= t_out) & (t_in > 1e-6) & (t_in < t_best)
        t_best[sel] = t_in[sel]
        for ax in range(3):
            f = sel & (face == ax)
            normal = np.zeros(3)
            normal[ax] = -np.sign(d[f, ax].mean()) if f.any() else 1.0
            colour[f] = np.asarray(box.colour_bgr, np.float32) * _shade(normal, light)
    return colour


def webcam_view(camera: CameraModel, cfg: SceneConfig, spec: GridSpec) -> View:
    """Build the webcam's static view of the room."""
    rays = pixel_rays(camera)
    floor_xy = floor_points(camera, rays[1:-1, 1:-1])
    room = make_room(cfg)
    texture = grid_texture(spec, TEXTURE_PX_PER_M)
    light = np.asarray(cfg.light_direction, dtype=np.float64)
    light = light / np.linalg.norm(light)
    R = camera.rotation()
    origin = camera.centre_g()
    h, w = camera.height, camera.width
    s = SAMPLES
    base = np.empty((h, w, 3), np.float32)
    rows = 60
    for y0 in range(0, h, rows):
        y1 = min(y0 + rows, h)
        crop = rays[y0:y1 + 2]
        fine = cv2.resize(crop, (crop.shape[1] * s, crop.shape[0] * s),
                          interpolation=cv2.INTER_LINEAR)[s:-s, s:-s]
        d_cv = np.concatenate([fine, np.ones(fine.shape[:-1] + (1,))], axis=-1).reshape(-1, 3)
        col = cast_room(origin, d_cv @ R, room, texture, light)
        col = col.reshape((y1 - y0) * s, w * s, 3)
        base[y0:y1] = cv2.resize(col, (w, y1 - y0), interpolation=cv2.INTER_AREA)
    # Objects hide the floor behind them: the shadow must not fall on them.
    floor_only = _sees_floor(camera, rays[1:-1, 1:-1], room)
    floor_xy = np.where(floor_only[..., None], floor_xy, np.nan)
    return make_view(camera, base, lighting_gain(cfg.webcam, seed_angle=2.0), rays, floor_xy)


def _sees_floor(camera: CameraModel, rays: NDArray, room: Room) -> NDArray[np.bool_]:
    """True where the pixel centre's ray reaches the floor before any box or wall."""
    R = camera.rotation()
    origin = camera.centre_g()
    d = np.concatenate([rays, np.ones(rays.shape[:-1] + (1,))], axis=-1).reshape(-1, 3) @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = -origin[2] / d[:, 2]
        ok = t_floor > 0
        p = origin + t_floor[:, None] * d
        ok &= (p[:, 0] > room.lo) & (p[:, 0] < room.hi) & (p[:, 1] > room.lo) & (p[:, 1] < room.hi)
        for box in room.boxes:
            t0 = (box.lo - origin) / d
            t1 = (box.hi - origin) / d
            t_in = np.nanmax(np.minimum(t0, t1), axis=1)
            t_out = np.nanmin(np.maximum(t0, t1), axis=1)
            ok &= ~((t_in <= t_out) & (t_in > 0) & (t_in < t_floor))
    return ok.reshape(rays.shape[:-1])

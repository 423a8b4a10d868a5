"""Exactness of the renderer: ball silhouettes and tag corners against the camera model.

Oracles, all independent of the renderer's code path:

- the silhouette of a sphere without distortion is an ellipse whose centre follows from the
  image conic ``A = c c^T - cos^2(alpha) I`` (c the unit direction to the centre);
- with distortion, the exact silhouette is the distorted tangent cone, whose area centroid is
  that of a 4000-gon through ``cv2.projectPoints``;
- the rendered ball's centroid is measured in the image: the ball's blue channel is 0, so the
  coverage of a pixel is ``1 - B / B_background`` whatever the shading and lighting gain;
- tag corners are measured in the image by locating each side of the black border with
  area sums across it (exact for an area-sampled straight edge) and intersecting the lines.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from hitme.gridlayout import layout_grid
from hitme.sphere_image import polygon_centroid
from simulate.cameras import overhead_camera, webcam_camera
from simulate.overhead import overhead_view
from simulate.presets import preset
from simulate.render import (
    BallLook,
    _ball_layer,
    _shade_ball,
    render_ball,
    sphere_silhouette_px,
    supersample_view,
)
from simulate.webcam import webcam_view

SMALL = preset("small")
BLUE_FREE = (0, 200, 240)


def _spec(cfg):
    g = cfg.grid
    return layout_grid(g.size_m, g.cells, g.tag_size_m, g.tag_every, g.family)


@pytest.fixture(scope="module")
def overhead():
    cam_cfg = dataclasses.replace(SMALL.overhead, lighting_gradient=0.0, vignetting=0.0)
    cam = overhead_camera(cam_cfg)
    return cam, overhead_view(cam, cam_cfg, _spec(SMALL))


@pytest.fixture(scope="module")
def webcam():
    cfg = dataclasses.replace(SMALL, webcam=dataclasses.replace(
        SMALL.webcam, width=320, height=240, focal_px=280.0, distractors=0,
        lighting_gradient=0.2, vignetting=0.2))
    cam = webcam_camera(cfg)
    return cam, webcam_view(cam, cfg, _spec(cfg))


def _look(specular=0.0):
    light = np.array(SMALL.light_direction) / np.linalg.norm(SMALL.light_direction)
    return BallLook(SMALL.ball.diameter_m / 2, BLUE_FREE, light, True, specular)


def _measured_centroid(view, centre):
    roi, patch = render_ball(view, [centre], _look(), 4, shadow=False)
    x0, y0, x1, y1 = roi
    bg = view.background[y0:y1, x0:x1, 0].astype(np.float64)
    alpha = 1.0 - patch[..., 0] / bg
    jj, ii = np.mgrid[y0:y1, x0:x1]
    return np.array([(alpha * ii).sum(), (alpha * jj).sum()]) / alpha.sum()


def test_silhouette_outline_centre_is_the_image_conic_centre():
    cam = overhead_camera(dataclasses.replace(SMALL.overhead, distortion=(0.0,) * 5))
    for centre in ([0.3, 0.4, 2.5], [2.6, 2.5, 0.085], [1.5, 1.5, 1.0]):
        C = cam.grid_to_camera(np.array([centre]))[0]
        c = C / np.linalg.norm(C)
        cos2 = 1 - (SMALL.ball.diameter_m / 2 / np.linalg.norm(C)) ** 2
        A = np.outer(c, c) - cos2 * np.eye(3)
        x0 = np.linalg.solve(A[:2, :2], -A[:2, 2])
        K = cam.camera_matrix
        expected = K[:2, :2] @ x0 + K[:2, 2]
        poly = sphere_silhouette_px(cam, np.array(centre), SMALL.ball.diameter_m / 2, n=4000)
        np.testing.assert_allclose(polygon_centroid(poly), expected, atol=2e-4)
        # ... and it is not the projection of the centre (perspective moves it outward).
        assert np.linalg.norm(expected - cam.project([centre])[0]) > 1e-3


@pytest.mark.parametrize("centre", [[1.5, 1.5, 0.085], [0.35, 0.3, 0.4], [2.7, 2.5, 1.2],
                                    [2.8, 0.2, 0.085], [0.4, 2.0, 2.0]])
def test_overhead_ball_centroid_matches_the_exact_silhouette(overhead, centre):
    cam, view = overhead
    centre = np.array(centre)
    measured = _measured_centroid(view, centre)
    exact = polygon_centroid(sphere_silhouette_px(cam, centre, 0.085, n=4000))
    assert np.linalg.norm(measured - exact) < 0.1
    assert np.linalg.norm(measured - exact) < 0.02  # what it actually achieves


def test_webcam_ball_centroid_matches_the_exact_silhouette(webcam):
    cam, view = webcam
    for centre in ([1.2, 1.0, 0.3], [0.9, 0.45, 0.085], [2.0, 1.4, 0.9]):
        centre = np.array(centre)
        measured = _measured_centroid(view, centre)
        exact = polygon_centroid(sphere_silhouette_px(cam, centre, 0.085, n=4000))
        assert np.linalg.norm(measured - exact) < 0.1
    # Near the camera the silhouette's centroid is far from the projected centre: comparing
    # with the projected centre would be wrong (docs/simulate.md, "Exactness").
    near = np.array([0.4, 0.25, 0.2])
    gap = polygon_centroid(sphere_silhouette_px(cam, near, 0.085, n=4000)) - cam.project([near])[0]
    assert np.linalg.norm(gap) > 1.0
    assert np.linalg.norm(_measured_centroid(view, near)
                          - polygon_centroid(sphere_silhouette_px(cam, near, 0.085, 4000))) < 0.1


def test_adaptive_ball_sampling_equals_full_supersampling(overhead, webcam):
    for cam, view in (overhead, webcam):
        centre = np.array([1.3, 1.1, 0.5])
        look = _look(specular=0.35)
        poly = sphere_silhouette_px(cam, centre, 0.085)
        x0, y0 = np.floor(poly.min(axis=0)).astype(int) - 3
        x1, y1 = np.ceil(poly.max(axis=0)).astype(int) + 3
        roi = (x0, y0, x1, y1)
        colour, alpha = _ball_layer(view, roi, np.array([centre]), look, 4)
        rays = supersample_view(view.rays_padded, x0, y0, x1, y1, 4)
        C = cam.grid_to_camera(centre[None])[0]
        col_ref, hit = _shade_ball(rays, C, look, cam.rotation() @ look.light_g)
        h, w = y1 - y0, x1 - x0
        alpha_ref = hit.reshape(h, 4, w, 4).mean(axis=(1, 3))
        np.testing.assert_allclose(alpha, alpha_ref, atol=1e-12)
        colour_ref = col_ref.reshape(h, 4, w, 4, 3).mean(axis=(1, 3))
        assert np.abs(colour - colour_ref).max() < 8.0  # shading sampled once inside


def _side_line(img, p, q, white, black, inside, half=2, margin=2.5):
    """Fit x = a + b y (or y = a + b x) to the black border's outer edge between p and q."""
    horizontal = abs(q[0] - p[0]) > abs(q[1] - p[1])
    pts = []
    if not horizontal:
        lo, hi = sorted([p[1], q[1]])
        for j in range(int(np.ceil(lo + margin)), int(np.floor(hi - margin)) + 1):
            x_pred = p[0] + (q[0] - p[0]) * (j - p[1]) / (q[1] - p[1])
            i0 = int(np.round(x_pred)) - half
            vals = (img[j, i0:i0 + 2 * half + 1] - black) / (white - black)
            white_len = vals.sum()
            # white outside: on the left when the inside is to the right
            edge = i0 - 0.5 + white_len if inside > 0 else i0 - 0.5 + (2 * half + 1) - white_len
            pts.append((j, edge))
        ys, xs = np.array(pts).T
        return "x", np.polyfit(ys, xs, 1)
    lo, hi = sorted([p[0], q[0]])
    for i in range(int(np.ceil(lo + margin)), int(np.floor(hi - margin)) + 1):
        y_pred = p[1] + (q[1] - p[1]) * (i - p[0]) / (q[0] - p[0])
        j0 = int(np.round(y_pred)) - half
        vals = (img[j0:j0 + 2 * half + 1, i] - black) / (white - black)
        white_len = vals.sum()
        edge = j0 - 0.5 + white_len if inside > 0 else j0 - 0.5 + (2 * half + 1) - white_len
        pts.append((i, edge))
    xs, ys = np.array(pts).T
    return "y", np.polyfit(xs, ys, 1)


def _intersect(l1, l2):
    (k1, (b1, a1)), (k2, (b2, a2)) = l1, l2
    # "x": x = a + b y ; "y": y = a + b x
    if k1 == "x" and k2 == "y":
        y = (a2 + b2 * a1) / (1 - b2 * b1)
        return np.array([a1 + b1 * y, y])
    if k1 == "y" and k2 == "x":
        return _intersect(l2, l1)
    raise ValueError("adjacent sides must be one near-vertical and one near-horizontal")


def test_rendered_tag_corners_match_the_projected_grid(overhead):
    cam, view = overhead
    spec = _spec(SMALL)
    from grid.floor import INK_RGB, PAPER_RGB

    img = cv2.cvtColor(np.ascontiguousarray(view.background), cv2.COLOR_BGR2GRAY).astype(float)
    white = float(np.dot([0.299, 0.587, 0.114], PAPER_RGB))
    black = float(np.dot([0.299, 0.587, 0.114], INK_RGB))
    errors = []
    for tag in spec.tags:
        corners = cam.project(np.column_stack([tag.corners_m, np.zeros(4)]))
        if (corners < 8).any() or (corners[:, 0] > cam.width - 9).any() or (
                corners[:, 1] > cam.height - 9).any():
            continue
        centre = corners.mean(axis=0)
        lines = []
        for k in range(4):
            p, q = corners[k], corners[(k + 1) % 4]
            mid = (p + q) / 2
            vertical = abs(q[0] - p[0]) < abs(q[1] - p[1])
            inside = np.sign(centre[0] - mid[0]) if vertical else np.sign(centre[1] - mid[1])
            lines.append(_side_line(img, p, q, white, black, inside))
        measured = np.array([_intersect(lines[k - 1], lines[k]) for k in range(4)])
        errors.append(np.linalg.norm(measured - corners, axis=1))
    errors = np.concatenate(errors)
    assert len(errors) >= 4 * 20
    print(f"tag corners: {len(errors)} corners, mean {errors.mean():.4f} px, max {errors.max():.4f} px")
    assert errors.max() < 0.1, errors.max()


def test_the_hand_holds_the_ball_until_release(overhead):
    from simulate.frame import ball_look, hand_centre, render_frame_float
    from simulate.physics import simulate_motion

    cam, view = overhead
    cfg = dataclasses.replace(SMALL, throws=dataclasses.replace(SMALL.throws, hold_s=0.3),
                              overhead=dataclasses.replace(SMALL.overhead, exposure_s=0.0))
    motion = simulate_motion(cfg)
    th = motion.throws[0]
    look = ball_look(cfg, cfg.overhead)
    held_t, free_t = th.release_s - 0.05, th.release_s + 0.05
    held, direction = motion.held([held_t, free_t])
    assert held.tolist() == [True, False]
    p, v, _ = motion.state([held_t])
    assert np.all(v == 0) and np.allclose(p[0], th.release_m)
    hand = hand_centre(p[0], direction[0], look.radius_m)
    u, w = cam.project(hand[None])[0].round().astype(int)
    with_hand = render_frame_float(view, motion, held_t, look, cfg.overhead, hand=True)
    without = render_frame_float(view, motion, held_t, look, cfg.overhead, hand=False)
    # The hand (skin: red > green > blue) covers the top of the ball, which is yellow (blue ~ 0).
    assert with_hand[w, u, 0] > 60 and without[w, u, 0] < 30

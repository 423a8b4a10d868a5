"""The ball detector against the bounce fit's observation model, through a preset's lens.

For each preset, a static, unshaded ball is rendered by the simulator (ray-cast, its exact
outline: ``simulate.render``) at random floor positions and heights (the centre on the floor
or 0.6 m up) over the preset's camera, encoded at the preset's CRF after two frames of the
empty floor and detected by ``annotate.ball.BallDetector``. Printed per preset, over the
image: the detected centre's radial offset from the model's centre (px: mean, sd and its
slope against the squared normalised radius rn^2, which a lens's distortion sets) and the
detected radius over the model's, less 1, for

- ``sphere_image``: :meth:`hitme.camera.CameraModel.sphere_image`, the outline's centroid and
  smaller semi-axis from rays of the tangent cone through the lens (the fit's model);
- ``closed form``: the ideal pinhole's ellipse (erratum 13) with its centre passed through the
  lens and its minor axis kept, as the model was before (erratum 19).

A constant radius ratio is the fit's rho; what the model must get right is the sd and the
slope. The detector's own scatter per frame is the centre's sd.

Usage::

    nice -n 10 .venv/bin/python benchmarks/bench_sphere_image.py --presets actioncam,hd,phone \\
        [--positions 40]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from annotate.ball import BallConfig, BallDetector
from annotate.video import read_frames
from hitme.camera import CameraModel
from hitme.video import write_video
from simulate.experiment import build_view, plan_scene
from simulate.frame import ball_look
from simulate.presets import preset as preset_config
from simulate.render import render_ball


def closed_form(cam: CameraModel, X: np.ndarray, radius_m: float):
    """The ideal pinhole's ellipse centre through the lens, and its minor semi-axis."""
    flat = CameraModel(cam.camera_matrix, np.zeros(5), cam.width, cam.height, cam.rvec,
                       cam.tvec)
    uv, r = flat.sphere_image(X, radius_m)
    n = flat.undistort_to_normalised(uv)
    return cam._lens(np.column_stack([n, np.ones(len(n))]))[0], r


def detect_static(view, look, cfg, centre_g: np.ndarray):
    """The detector's observation of a static ball at ``centre_g`` (None if not found)."""
    roi, patch = render_ball(view, centre_g[None], look, 4, False)
    if roi is None:
        return None
    img = view.background.copy()
    x0, y0, x1, y1 = roi
    img[y0:y1, x0:x1] = patch
    floor = np.clip(view.background + 0.5, 0, 255).astype(np.uint8)
    img = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ball.mp4"
        write_video(path, [floor, floor, img], np.arange(3) / 30, crf=cfg.overhead.crf)
        det = BallDetector(BallConfig())
        return [det.detect(f) for f in read_frames(path)][-1]


def residuals(name: str, positions: int, seed: int = 1) -> np.ndarray:
    """Rows (rn^2, radial offset and radius ratio - 1 against sphere_image, the same against
    the closed form) of ``positions`` detected static balls through preset ``name``."""
    cfg = dataclasses.replace(preset_config(name), seed=seed)
    scene = plan_scene(cfg)
    cam = scene.cameras["overhead"]
    view = build_view(scene, "overhead")
    look = dataclasses.replace(ball_look(cfg, cfg.overhead), shading=False, specular=0.0)
    R, K = look.radius_m, cam.camera_matrix
    rng = np.random.default_rng(seed)
    rows = []
    while len(rows) < positions:
        X = np.array([[rng.uniform(0, 4), rng.uniform(0, 4), rng.choice([R, 0.6])]])
        uv, r = cam.sphere_image(X, R)
        margin = 3 * r[0]
        if not (margin < uv[0, 0] < cam.width - margin and margin < uv[0, 1] < cam.height - margin):
            continue
        obs = detect_static(view, look, cfg, X[0])
        if obs is None:
            continue
        det = np.array([obs.u_px, obs.v_px])
        rad = uv[0] - K[:2, 2]
        rn = np.linalg.norm(rad) / K[0, 0]
        rad /= max(np.linalg.norm(rad), 1e-9)
        cuv, cr = closed_form(cam, X, R)
        rows.append([rn**2, (det - uv[0]) @ rad, obs.radius_px / r[0] - 1,
                     (det - cuv[0]) @ rad, obs.radius_px / cr[0] - 1])
    return np.array(rows)


def report(name: str, rows: np.ndarray) -> str:
    """Mean, sd and slope against rn^2 of each residual, for both models."""
    lines = [f"{name}: {len(rows)} static balls, rn^2 up to {rows[:, 0].max():.2f}"]
    for label, k in (("sphere_image", 1), ("closed form", 3)):
        for what, j, unit in (("radial offset", k, "px"), ("radius ratio - 1", k + 1, "")):
            slope = np.polyfit(rows[:, 0], rows[:, j], 1)[0]
            scale, u = (1.0, " px") if unit else (100.0, " %")
            lines.append(f"  {label:12s} {what:16s} mean {scale * rows[:, j].mean():+.3f}{u}, "
                         f"sd {scale * rows[:, j].std():.3f}{u}, slope vs rn^2 "
                         f"{scale * slope:+.3f}{u}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", default="actioncam,hd")
    ap.add_argument("--positions", type=int, default=40)
    args = ap.parse_args()
    for name in args.presets.split(","):
        print(report(name, residuals(name, args.positions)), flush=True)


if __name__ == "__main__":
    main()

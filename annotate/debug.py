"""``--debug DIR``: pictures and tables to check an annotation by eye.

Writes into DIR:

- ``overlay.png``: the first keyframe with the tag corners used (green) and rejected
  (red, when any), the grid lines projected through the solved camera (blue), every ball
  detection (yellow dots) and each throw's fitted flight projected back into the image
  (magenta), with the bounces marked and numbered;
- ``throw_<n>.png``: per throw, image-residual traces (px) against time with the bounce times;
- ``observations.csv``: every per-frame ball detection, with its throw, whether the fit kept
  it, and its residual.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from annotate.fitconfig import FitConfig
from annotate.trajectory import predict, trajectory
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M
from hitme.fileio import write_csv_atomic
from hitme.outputs import Outputs

DEBUG_FILES: tuple[str, ...] = ("overlay.png", "observations.csv")
"""The files every ``--debug`` folder gets (and one ``throw_<n>.png`` per throw)."""


def _png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _poly(img, pts, colour, thickness=1):
    pts = np.asarray(pts)
    ok = np.all(np.isfinite(pts), axis=1)
    if ok.sum() >= 2:
        cv2.polylines(img, [np.round(pts[ok] * 4).astype(np.int32)], False, colour, thickness,
                      cv2.LINE_AA, shift=2)


def overlay(result) -> np.ndarray:
    """The overlay picture (BGR uint8) of an :class:`annotate.pipeline.AnnotateResult`."""
    rect = result.rectification
    cam = rect.camera
    if result.keyframe_y is not None:
        img = cv2.cvtColor(result.keyframe_y, cv2.COLOR_GRAY2BGR)
    else:
        img = np.full((cam.height, cam.width, 3), 128, np.uint8)
    size, cells = result.summary.get("grid_size_m"), result.summary.get("grid_cells")
    if size and cells:
        s = np.linspace(0.0, size, 200)
        for k in range(int(cells) + 1):
            c = k * size / cells
            for pts in (np.c_[np.full_like(s, c), s, 0 * s], np.c_[s, np.full_like(s, c), 0 * s]):
                _poly(img, cam.project(pts), (255, 128, 0))
    for p in rect.corners.image_px:
        cv2.circle(img, (int(round(p[0])), int(round(p[1]))), 3, (0, 200, 0), 1, cv2.LINE_AA)
    obs = result.observations
    for u, v in obs[["u_px", "v_px"]].to_numpy() if len(obs) else []:
        cv2.circle(img, (int(round(u)), int(round(v))), 2, (0, 230, 255), -1)
    h = None
    for n, (tr, fit) in enumerate(result.fits, start=1):
        nb = len(fit.t_s)
        cfg = FitConfig(ball_diameter_m=result.summary.get("diameter_m", DEFAULT_BALL_DIAMETER_M))
        h = cfg.contact_height_m
        t = np.linspace(tr.t_s[fit.inliers][0], tr.t_s[-1], 400)
        xg = trajectory(fit.params, fit.layout, t, cfg)
        _poly(img, cam.project(xg), (255, 0, 255), 2)
        for k in range(nb):
            p = cam.project(np.r_[fit.xy_m[k], h][None])[0]
            q = (int(round(p[0])), int(round(p[1])))
            cv2.drawMarker(img, q, (0, 0, 255), cv2.MARKER_CROSS, 14, 2)
            cv2.putText(img, f"{n}.{k + 1}", (q[0] + 6, q[1] - 6), cv2.FONT_HERSHEY_SIMPLEX,
                        0.5, (0, 0, 255), 1, cv2.LINE_AA)
    return img


def write_debug(outputs: Outputs, folder: str | os.PathLike, result) -> None:
    """Stage the debug pictures and tables of ``result`` in ``folder``, an output folder
    of ``outputs`` (published with the command's other outputs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(folder)
    outputs.write_bytes(d / "overlay.png", _png(overlay(result)))
    cam = result.rectification.camera
    rows = []
    for n, (tr, fit) in enumerate(result.fits, start=1):
        cfg = FitConfig(ball_diameter_m=result.summary.get("diameter_m", DEFAULT_BALL_DIAMETER_M),
                        exposure_s=result.summary.get("exposure_s") or 0.0)
        uv, r = predict(fit.params, fit.layout, tr.t_s, cam, cfg)
        res = tr.uv_px - uv
        for i in range(len(tr.t_s)):
            rows.append({"throw": n, "frame": int(tr.frame[i]), "t_s": tr.t_s[i],
                         "u_px": tr.uv_px[i, 0], "v_px": tr.uv_px[i, 1], "r_px": tr.r_px[i],
                         "du_px": res[i, 0], "dv_px": res[i, 1], "dr_px": tr.r_px[i] - r[i],
                         "inlier": bool(fit.inliers[i])})
        fig, ax = plt.subplots(figsize=(8, 3))
        ax.plot(tr.t_s, res[:, 0], ".-", label="u residual")
        ax.plot(tr.t_s, res[:, 1], ".-", label="v residual")
        ax.plot(tr.t_s[~fit.inliers], res[~fit.inliers, 0], "kx", label="rejected")
        for t in fit.t_s:
            ax.axvline(t, color="r", lw=0.8)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("px")
        ax.set_ylim(-5, 5)
        ax.set_title(f"throw {n}: image residuals of the fitted flight (red: bounces)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(outputs.stage(d / f"throw_{n}.png"), format="png", dpi=100)
        plt.close(fig)
    write_csv_atomic(outputs.stage(d / "observations.csv"), pd.DataFrame(rows))

"""The ball detections of ``annotate bounces`` against the simulator's exact truth.

Used by ``bench_annotate.py --residuals``: where the bounce errors come from.

- Per frame: the detected centre and radius against the *exact observation*, the mean over
  the simulator's own exposure instants (``simulate.frame.exposure_offsets``) of the image of
  the true sphere (:meth:`hitme.camera.CameraModel.sphere_image`, the fit's observation
  model), with the exact camera. Bias and scatter of u, v (px) near the floor and higher up;
  the radius as a ratio to the exact one (the fit scales it by its own rho).
- Per bounce: each throw refitted (:func:`annotate.selection.fit_throw`, the settings the
  command used) three ways: on the exact observations (what the model itself leaves), on the
  exact ones plus white noise of the detections' own per-frame scatter (the noise floor), and
  on the real detections. Real minus noise floor is what the detections' *correlated* errors
  cost.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd

from annotate import selection
from annotate.errors import BallNotFoundError
from annotate.fitconfig import FitConfig
from annotate.throws import Track

LOW_M = 0.3
"""Centre heights below this are "near the floor" in the per-frame table."""


def exact_observations(d: Path, seed: int, res) -> list[tuple[Track, Track, np.ndarray]]:
    """Per fitted throw: (detections, exact observations, true centre heights)."""
    from simulate.experiment import plan_scene
    from simulate.frame import exposure_offsets
    from simulate.presets import preset

    cfg = dataclasses.replace(preset("hd"), seed=seed)
    scene = plan_scene(cfg)
    cam, t_true = scene.cameras["overhead"], scene.frames["overhead"].t_true_s
    offsets = exposure_offsets(cfg.overhead)
    radius = cfg.ball.diameter_m / 2
    out = []
    for tr, _ in res.fits:
        t = t_true[tr.frame][:, None] + offsets[None, :]
        p, _, which = scene.motion.state(t.ravel())
        uv, r = cam.sphere_image(p, radius)
        S = len(offsets)
        ok = (which.reshape(-1, S) > 0).all(axis=1)
        exact = Track(tr.t_s, uv.reshape(-1, S, 2).mean(1), r.reshape(-1, S).mean(1), tr.frame)
        z = p[:, 2].reshape(-1, S).mean(1)
        out.append((tr.subset(ok), exact.subset(ok), z[ok]))
    return out


def frame_residuals(throws, res) -> pd.DataFrame:
    """One row per kept (inlier) frame: du, dv (px), radius ratio, true height."""
    rows = []
    for (tr, exact, z), (full, fit) in zip(throws, res.fits, strict=True):
        keep = np.isin(tr.frame, full.frame[fit.inliers])
        e = tr.uv_px - exact.uv_px
        rows.append(pd.DataFrame({"du": e[keep, 0], "dv": e[keep, 1],
                                  "ratio": (tr.r_px / exact.r_px)[keep], "z": z[keep],
                                  "t": tr.t_s[keep]}))
    return pd.concat(rows, ignore_index=True)


CONTACT_M = 0.25
"""Centre heights below this, nearest a true bounce, are that contact's frames."""


def contact_bias(seeds: list[tuple[pd.DataFrame, pd.DataFrame]]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Each contact's own bias over ``(frames, truth bounces)`` of several seeds: per true
    bounce, the mean (du, dv) of its frames below ``CONTACT_M`` (nearest that bounce in
    time); returned as the rms of those means and that rms less their own noise (the low
    frames' scatter over the square root of their number), px, u and v.
    ``FitConfig.local_bias_px`` allows for the second."""
    means, counts, lows = [], [], []
    for frames, truth in seeds:
        low = frames[frames.z < CONTACT_M]
        tb = truth.t_s.to_numpy()
        k = np.argmin(np.abs(low.t.to_numpy()[:, None] - tb[None, :]), axis=1)
        for _, g in low.groupby(k):
            if len(g) >= 2:
                means.append([g.du.mean(), g.dv.mean()])
                counts.append(len(g))
        lows.append(low)
    low = pd.concat(lows, ignore_index=True)
    sd = np.array([low.du.std(), low.dv.std()])
    rms = np.sqrt(np.mean(np.square(means), axis=0))
    excess = np.sqrt(np.maximum(rms**2 - np.mean(1.0 / np.asarray(counts)) * sd**2, 0.0))
    return rms, excess


def bounce_errors(throws, res, truth: pd.DataFrame, sd_px: float, sd_r: float,
                  rng: np.random.Generator) -> dict[str, list]:
    """(t, x, y) errors of the refits on exact, exact + white noise and real observations."""
    fitcfg = FitConfig(ball_diameter_m=res.summary["diameter_m"],
                       exposure_s=res.summary["exposure_s"])
    camera = res.rectification.camera
    tt = truth.t_s.to_numpy()
    out: dict[str, list] = {"exact observations": [], "exact + white noise": [],
                            "real detections": []}
    for tr, exact, _ in throws:
        noisy = Track(exact.t_s, exact.uv_px + rng.normal(0.0, sd_px, exact.uv_px.shape),
                      exact.r_px + rng.normal(0.0, sd_r, len(exact.t_s)), exact.frame)
        for key, track in zip(out, (exact, noisy, tr), strict=True):
            try:
                f = selection.fit_throw(track, camera, fitcfg)
            except BallNotFoundError:
                continue
            for t, xy in zip(f.t_s, f.xy_m, strict=True):
                j = int(np.argmin(np.abs(tt - t)))
                out[key].append([t - tt[j], xy[0] - truth.x_m.iloc[j], xy[1] - truth.y_m.iloc[j]])
    return out


def report(frames: pd.DataFrame, bounces: dict[str, list], sd_px: float,
           contact: tuple[np.ndarray, np.ndarray] | None = None) -> str:
    """The printed summary of :func:`frame_residuals`, :func:`contact_bias` and
    :func:`bounce_errors`."""
    lines = []
    for name, m in (("near the floor", frames.z < LOW_M), ("higher", frames.z >= LOW_M)):
        f = frames[m]
        lines.append(f"  per frame, {name} ({len(f)}): bias du {f.du.mean():+.3f} dv "
                     f"{f.dv.mean():+.3f} px, sd {f.du.std():.3f} {f.dv.std():.3f} px; radius "
                     f"ratio {f.ratio.mean():.4f} (sd {f.ratio.std():.4f})")
    if contact is not None:
        lines.append(f"  each contact's own bias (mean of its frames below {CONTACT_M} m): rms "
                     f"{contact[0][0]:.3f} {contact[0][1]:.3f} px, less their noise "
                     f"{contact[1][0]:.3f} {contact[1][1]:.3f} px")
    lines.append(f"  refits ({sd_px:.2f} px white noise = the detections' own scatter):")
    for key, e in bounces.items():
        a = np.asarray(e).reshape(-1, 3)
        lines.append(f"    {key:22s} {len(a)} bounces: time RMS "
                     f"{1e3 * np.sqrt(np.mean(a[:, 0]**2)):.2f} ms, floor RMS "
                     f"{1e3 * np.sqrt(np.mean(a[:, 1]**2 + a[:, 2]**2)):.2f} mm (median "
                     f"{1e3 * np.median(np.hypot(a[:, 1], a[:, 2])):.2f} mm)")
    return "\n".join(lines)

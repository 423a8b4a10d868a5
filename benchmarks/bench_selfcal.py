"""Self-calibration without a camera file on near-overhead 1080p footage (issue 15).

For each seed, the ``hd`` preset (1920x1080, 30 fps, every nuisance of real footage) with its
tilted camera replaced by a near-overhead one is generated once into ``--dir`` (default under
/tmp, never the repository; the webcam, which annotate does not read, rendered cheaply):

- the tilt from the vertical spreads over 0-5 degrees across the seeds (``scene_for``), the
  focal length over 1000-1300 px, the radial distortion k1 from 0 down to -0.3 (k2 = -k1/3,
  the hd preset's ratio);
- ``THROWS`` throws per seed (1080p renders slowly on a shared machine).

Each video is annotated by the library call of ``annotate bounces`` with ``--readout 0`` (a
global shutter: this is not the rolling-shutter benchmark), with the simulator's exact camera
file and without any (self-calibrated from the tags, the ball's diameter and gravity), and
compared with ``truth_bounces.csv`` (``bench_annotate.match``). Printed per seed and pooled:
bounces found, missed and spurious, floor-point RMS (mm), time RMS (ms), the fraction of
errors within 2 sigma for t, x, y, the delay the video-only times show
(``bench_annotate.delay_allowances``) and each session's median time error, which an estimated
audio offset carries into all its refined times (``bench_annotate.session_offsets``), and the
recovered focal length +- its sigma against the true one.

``--residuals``: the detections against the simulator's exact image of the ball, with the
exact camera file (``detection_truth``, as ``bench_annotate.py --residuals`` prints them for
the hd scenes): the near-overhead, wide-lens scenes' detection biases; with ``--lit-table
DIR`` their per-throw pulls along the lit side in ``DIR/overhead.csv``.

``--focal-terms``: where the focal length's bias comes from. Per seed, the self-calibration's
profile over f (11 focal lengths within +-5 % of the true one,
:func:`annotate.selfcal.focal_terms`) split into the tags' term, the flights' centre and
radius terms and all the flights, on the real detections; then the flights again on the
*exact observations* (the simulator's true sphere images, averaged over its exposure
instants, the fit's observation model, plus white noise of the detections' own scatter) and
on the detections with only the centres' radial error (along the line from the camera's
nadir, the direction of a raised ball's parallax) replaced by the exact one. Printed as %
off the true focal length.

Usage::

    nice -n 10 .venv/bin/python benchmarks/bench_selfcal.py --seeds 1-10 \\
        [--dir /tmp/hitme-bench-selfcal] [--focal-terms]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from bench_annotate import delay_allowances, match, residual_report, rms_z, session_offsets
from clirun import (
    CHEAP_WEBCAM,
    add_lit_table_option,
    ensure_experiment,
    lit_table_path,
    parse_seeds,
    scene_config,
)

from annotate.fitconfig import FitConfig
from annotate.pipeline import AnnotateConfig, annotate_bounces
from annotate.selfcal import focal_terms
from annotate.throws import Track

THROWS = 3
"""Throws per seed (3 bounces each)."""
SEEDS_SPREAD = 10
"""The tilt, focal length and k1 spread over this many seeds (then repeat)."""


def scene_for(seed: int) -> dict:
    """The near-overhead camera of one seed: tilt (deg), focal (px), k1, k2, and its TOML."""
    u = ((seed - 1) % SEEDS_SPREAD) / (SEEDS_SPREAD - 1)
    tilt = 5.0 * ((seed * 7) % SEEDS_SPREAD) / (SEEDS_SPREAD - 1)
    focal = float(round(1000.0 + 300.0 * ((seed * 3) % SEEDS_SPREAD) / (SEEDS_SPREAD - 1)))
    k1 = -0.3 * u
    k2 = -k1 / 3.0
    height = 4.8
    y = 2.0 - height * np.tan(np.radians(tilt))
    toml = CHEAP_WEBCAM + (
        "\n[overhead]\n"
        f"focal_px = {focal:.1f}\n"
        f"position_m = [2.0, {y:.4f}, {height}]\n"
        "look_at_m = [2.0, 2.0, 0.0]\n"
        f"distortion = [{k1:.4f}, {k2:.4f}, 0.0008, -0.0006, 0.0]\n"
    )
    return {"tilt_deg": tilt, "focal_px": focal, "k1": k1, "k2": k2, "toml": toml}


def session(d: Path, with_camera: bool) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """One annotation against the truth: its row, errors (M, 3), z-scores (M, 3) and the
    video-only times' errors, z-scores and sigmas (M, 3) (``bench_annotate.match``)."""
    res = annotate_bounces(AnnotateConfig(
        video=d / "overhead.mp4", grid=d / "grid.json",
        camera=(d / "overhead_camera.yaml") if with_camera else None, readout_s=0.0))
    truth = pd.read_csv(d / "truth_bounces.csv")
    e, z, tv, missed, spurious = match(res.bounces, truth)
    rect = res.summary["rectification"]
    row = {
        "camera": with_camera, "bounces": len(res.bounces), "truth": len(truth),
        "missed": missed, "spurious": spurious,
        "floor_rms_mm": 1e3 * float(np.sqrt(np.mean(e[:, 1] ** 2 + e[:, 2] ** 2))),
        "time_rms_ms": 1e3 * float(np.sqrt(np.mean(e[:, 0] ** 2))),
        **{f"in2s_{c}": float(np.mean(np.abs(z[:, i]) < 2)) for i, c in enumerate("txy")},
        "f_px": rect["focal_px"], "sigma_f_px": rect["sigma_focal_px"] or 0.0,
        "method": rect["method"], "warnings": len(res.summary["warnings"]),
        "keyframes": (rect["keyframes"] or {}).get("pooled", 1),
    }
    return row, e, z, tv


def exact_tracks(d: Path, seed: int, tracks: list[Track], radial_only: bool) -> list[Track]:
    """The tracks' exact observations (radii scaled by the detections' median ratio, which
    the fit's own rho absorbs; white noise of the detections' scatter added), or the
    detections with only their centres' radial error from the nadir replaced
    (``radial_only``)."""
    from simulate.experiment import plan_scene
    from simulate.frame import exposure_offsets

    cfg = scene_config(d, "hd", seed, THROWS)
    scene = plan_scene(cfg)
    cam, t_true = scene.cameras["overhead"], scene.frames["overhead"].t_true_s
    offsets = exposure_offsets(cfg.overhead)
    c = cam.centre_g()
    nadir = cam.project(np.array([[c[0], c[1], 0.0]]))[0]
    out, rng = [], np.random.default_rng(seed)
    for tr in tracks:
        p, _, which = scene.motion.state((t_true[tr.frame][:, None] + offsets).ravel())
        uv, r = cam.sphere_image(p, cfg.ball.diameter_m / 2)
        n = len(offsets)
        uv, r = uv.reshape(-1, n, 2).mean(1), r.reshape(-1, n).mean(1)
        ok = (which.reshape(-1, n) > 0).all(axis=1)
        if radial_only:
            out_dir = (uv - nadir) / np.linalg.norm(uv - nadir, axis=1)[:, None]
            radial = np.sum((tr.uv_px - uv) * out_dir, axis=1)
            out.append(Track(tr.t_s, tr.uv_px - radial[:, None] * out_dir, tr.r_px,
                             tr.frame).subset(ok))
        else:  # with white noise of the detections' own scatter (a noise-free track has
            # no scale for the flights' chi^2)
            ratio = float(np.median(tr.r_px[ok] / r[ok]))
            sd = 1.4826 * np.median(np.abs(tr.uv_px[ok] - uv[ok]
                                           - np.median(tr.uv_px[ok] - uv[ok], axis=0)), axis=0)
            sd_r = 1.4826 * np.median(np.abs(tr.r_px[ok] - ratio * r[ok]))
            out.append(Track(tr.t_s, uv + rng.normal(0, 1, uv.shape) * sd,
                             ratio * r + rng.normal(0, sd_r, len(r)), tr.frame).subset(ok))
    return out


def focal_rows(d: Path, seed: int) -> None:
    """The ``--focal-terms`` line of one seed (module docstring)."""
    res = annotate_bounces(AnnotateConfig(video=d / "overhead.mp4", grid=d / "grid.json",
                                          readout_s=0.0))
    rect, tracks = res.rectification, [tr for tr, _ in res.fits]
    f_true = scene_for(seed)["focal_px"]
    cfg = FitConfig(ball_diameter_m=res.summary["diameter_m"],
                    exposure_s=res.summary["exposure_s"])
    w, h = res.summary["video"]["width"], res.summary["video"]["height"]
    focals = f_true * np.exp(np.linspace(-0.05, 0.05, 11))
    det = focal_terms(rect, rect.corners, tracks, cfg, w, h, focals)
    exact = focal_terms(rect, rect.corners, exact_tracks(d, seed, tracks, False), cfg, w, h,
                        focals)
    radial = focal_terms(rect, rect.corners, exact_tracks(d, seed, tracks, True), cfg, w, h,
                         focals)

    def pct(v):
        return f"{100 * (v[0] / f_true - 1):+.2f} +- {100 * v[1] / f_true:.2f} %"

    annotated = 100 * (rect.camera.camera_matrix[0, 0] / f_true - 1)
    print(f"seed={seed} f_true={f_true:.0f} annotated {annotated:+.2f} % | tags "
          f"{pct(det['tags'])} | centres {pct(det['centres'])} | radii {pct(det['radii'])}"
          f" | flights {pct(det['flights'])} | flights on exact "
          f"observations {pct(exact['flights'])} | centres with their radial error removed "
          f"{pct(radial['centres'])}", flush=True)


def pooled(label: str, rows: pd.DataFrame, errs: list, zs: list, tvs: list) -> None:
    e, z = np.concatenate(errs), np.abs(np.concatenate(zs))
    print(f"{label}: {len(rows)} seeds, {int(rows.truth.sum())} true bounces, found "
          f"{int(rows.bounces.sum())}, missed {int(rows.missed.sum())}, spurious "
          f"{int(rows.spurious.sum())}")
    print(f"  floor-point RMS {1e3 * np.sqrt(np.mean(e[:, 1]**2 + e[:, 2]**2)):.2f} mm "
          f"(max {1e3 * np.max(np.hypot(e[:, 1], e[:, 2])):.2f} mm), time RMS "
          f"{1e3 * np.sqrt(np.mean(e[:, 0]**2)):.2f} ms; within 2 sigma: t "
          f"{np.mean(z[:, 0] < 2):.1%}, x {np.mean(z[:, 1] < 2):.1%}, y "
          f"{np.mean(z[:, 2] < 2):.1%}, all {np.mean(z < 2):.1%}")
    # One session past 2 sigma moves t's fraction by a ninth: the rms z is the finer check.
    print(f"  {rms_z(z, np.concatenate(tvs), len(rows))}")
    print(f"  {delay_allowances(np.concatenate(tvs))}")
    print(f"  {session_offsets(errs, zs)}")
    if not rows.camera.iloc[0]:
        zf = (rows.f_px - rows.f_true) / rows.sigma_f_px.replace(0, np.nan)
        print(f"  focal length: rms error {np.sqrt(np.mean((rows.f_px - rows.f_true)**2)):.1f}"
              f" px, |error| < 2 sigma in {np.mean(np.abs(zf) < 2):.0%} of the seeds")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--dir", default=str(Path(tempfile.gettempdir()) / "hitme-bench-selfcal"))
    ap.add_argument("--render-only", action="store_true", help="generate the footage, stop")
    ap.add_argument("--focal-terms", action="store_true",
                    help="where the focal length's bias comes from (module docstring)")
    ap.add_argument("--residuals", action="store_true",
                    help="the detections against the exact truth, with the exact camera file "
                    "(bench_annotate.residual_report): the near-overhead scenes' bias sizes")
    add_lit_table_option(ap)
    args = ap.parse_args()
    root = Path(args.dir)
    seeds = parse_seeds(args.seeds)
    rows = []
    errs, zs, tvs = ({True: [], False: []} for _ in range(3))
    for seed in seeds:
        d = ensure_experiment(root / f"overhead{seed}", "hd", seed, THROWS, scene_for(seed)["toml"])
        if args.render_only:
            continue
        if args.focal_terms:
            focal_rows(d, seed)
            continue
        sc = scene_for(seed)
        for with_camera in (True, False):
            row, e, z, tv = session(d, with_camera)
            row = {"seed": seed, "tilt_deg": sc["tilt_deg"], "k1": sc["k1"],
                   "f_true": sc["focal_px"], **row,
                   "f_err_pct": 100 * (row["f_px"] / sc["focal_px"] - 1)}
            rows.append(row)
            errs[with_camera].append(e)
            zs[with_camera].append(z)
            tvs[with_camera].append(tv)
            print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in row.items()), flush=True)
    if args.render_only or args.focal_terms:
        return
    if args.residuals:
        print("detections against the exact truth (the exact camera file):")
        print(residual_report([(s, root / f"overhead{s}") for s in seeds], "hd", THROWS,
                              readout_s=0.0,
                              lit_table=lit_table_path(args.lit_table, "overhead", args)),
              flush=True)
    table = pd.DataFrame(rows)
    print()
    for with_camera in (True, False):
        label = "with --camera (the exact file)" if with_camera else "without --camera"
        pooled(label, table[table.camera == with_camera], errs[with_camera], zs[with_camera],
               tvs[with_camera])


if __name__ == "__main__":
    main()

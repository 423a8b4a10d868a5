"""``annotate bounces --camera`` and ``annotate calibrate`` through a fisheye lens (issue 15).

Floor: for each seed, ``simulate experiment --preset fisheye`` (the hd scene through a ~150 deg
action-camera fisheye lens, 3 m up: docs/simulate.md) and, for the same scene through the hd
preset's pinhole lens, ``--preset hd``, both with ``--throws 2`` (6 bounces) and the webcam
rendered cheaply (annotate does not read it), generated once into ``--dir`` (default under
/tmp, never the repository) and reused. Each is annotated with the simulator's camera file and
compared with ``truth_bounces.csv`` (``bench_annotate.match``): floor-point RMS (mm), time RMS
(ms; also the video-only time before the audio refinement), missed and spurious bounces, the
fraction of errors within 2 sigma (t, x, y pooled);
``--self-calibration`` also annotates each without ``--camera`` (the intrinsics calibrated
from the tags through OpenCV's pinhole model).

Calibration (``--calibration N``): ``simulate calibration --lens fisheye`` sessions of
``--views`` ChArUco poses at 1280x720, calibrated with ``--model fisheye`` against the
simulator's exact camera (``bench_calibration.one_seed``): focal length (%) and principal
point (px) errors, and |error| / stated sigma.

Usage::

    nice -n 10 .venv/bin/python benchmarks/bench_fisheye.py --seeds 1-10 --calibration 10 \\
        [--self-calibration] [--dir /tmp/hitme-bench-fisheye]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from bench_annotate import match
from bench_calibration import one_seed, summary
from clirun import CHEAP_WEBCAM, ensure_experiment, parse_seeds
from timing import best_of

BIN = Path(sys.executable).parent
THROWS = 2
PRESETS = ("fisheye", "hd")


def session(d: Path, camera: bool = True) -> dict:
    """``annotate bounces`` on one experiment (with the simulator's camera file, or without
    one: self-calibrated from the tags), matched to the truth."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "b.csv"
        cmd = [str(BIN / "annotate"), "bounces", str(d / "overhead.mp4"), "--grid",
               str(d / "grid.json"), "-o", str(out), "--force", "--json"]
        if camera:
            cmd += ["--camera", str(d / "overhead_camera.yaml")]
        wall, done = best_of(lambda: subprocess.run(cmd, check=True, capture_output=True,
                                                   text=True), repeats=1)
        bounces = pd.read_csv(out)
    truth = pd.read_csv(d / "truth_bounces.csv")
    e, z, tv, missed, spurious = match(bounces, truth)
    rect = json.loads(done.stdout)["rectification"]
    return {"e": e, "z": z, "tv": tv, "missed": missed, "spurious": spurious,
            "n_truth": len(truth),
            "rms_px": rect["rms_px"], "wall_s": wall}


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if len(a) else float("nan")


def report(preset: str, sessions: list[dict]) -> None:
    e = np.concatenate([s["e"] for s in sessions])
    z = np.abs(np.concatenate([s["z"] for s in sessions]))
    tv = np.concatenate([s["tv"] for s in sessions])
    print(f"{preset}: {len(sessions)} seeds, {sum(s['n_truth'] for s in sessions)} true "
          f"bounces, missed {sum(s['missed'] for s in sessions)}, spurious "
          f"{sum(s['spurious'] for s in sessions)}; tag corners "
          f"{np.median([s['rms_px'] for s in sessions]):.3f} px RMS (median)")
    print(f"  floor RMS {1e3 * _rms(np.hypot(e[:, 1], e[:, 2])):.2f} mm, time RMS "
          f"{1e3 * _rms(e[:, 0]):.2f} ms (video only {1e3 * _rms(tv[:, 0]):.2f} ms), within 2 "
          f"sigma {np.mean(z < 2):.1%} (t "
          f"{np.mean(z[:, 0] < 2):.0%}, x {np.mean(z[:, 1] < 2):.0%}, y {np.mean(z[:, 2] < 2):.0%})"
          f"; annotate {np.median([s['wall_s'] for s in sessions]):.1f} s a session (median)")


def calibration(n: int, views: int) -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, n + 1):
            r = one_seed(seed, views, 1280, 720, Path(tmp), lens="fisheye")
            rows.append(r)
            print(f"calibration seed {seed:2d}: {r['found']}/{views} views, rms {r['rms_px']:.3f} "
                  f"px, f err {r['f_err_pct']:+.3f} % ({r['z_f']:.1f} σ), principal point err "
                  f"{r['pp_err_px']:.2f} px ({r['z_cx']:.1f}, {r['z_cy']:.1f} σ)", flush=True)
    print(f"fisheye calibration, {len(rows)} sessions of {views} poses at 1280x720:")
    print(summary(rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()) / "hitme-bench-fisheye")
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--calibration", type=int, default=0, help="Calibration sessions (0: none).")
    ap.add_argument("--self-calibration", action="store_true",
                    help="Also annotate each session without --camera.")
    ap.add_argument("--views", type=int, default=40)
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    for preset in args.presets.split(","):
        if not preset:
            continue
        folders = [ensure_experiment(args.dir / f"{preset}{s}", preset, s, THROWS, CHEAP_WEBCAM)
                   for s in seeds]
        report(f"{preset} --camera", [session(d) for d in folders])
        if args.self_calibration:
            report(f"{preset} without --camera", [session(d, camera=False) for d in folders])
    if args.calibration:
        calibration(args.calibration, args.views)


if __name__ == "__main__":
    main()

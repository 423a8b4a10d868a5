"""Accuracy of `annotate calibrate` on simulated ChArUco footage, against the exact camera.

For each seed, `simulate calibration` draws a camera (60-75 deg field, principal point up to
2 % off centre, k1 in [-0.3, -0.05]) and films the board charuco:9x6:0.04:0.03 at --views
poses (H.264, one pose a frame); `annotate calibrate` then calibrates from the video. Printed
per seed and over all seeds: the focal length's error (%), the principal point's error (px),
and each error over the σ the calibration stated (|error| / σ; a σ that covers the errors
gives about 68 % below 1 and 95 % below 2).

    python benchmarks/bench_calibration.py [--seeds 10] [--views 40] [--size 1280x720]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from annotate.calibrate import calibrate_footage, charuco_finder
from simulate.calibration import plan_footage, write_footage


def one_seed(seed: int, views: int, width: int, height: int, folder: Path,
             lens: str = "pinhole") -> dict:
    plan = plan_footage(seed, width, height, views, lens=lens)
    paths = write_footage(folder / f"seed{seed}", plan)
    res = calibrate_footage([paths["board.mp4"]], charuco_finder(plan.board),
                            "fisheye" if lens == "fisheye" else "pinhole5")
    cal = res.calibration
    k, t = cal.camera.camera_matrix, plan.camera.camera_matrix
    f_err = k[0, 0] - t[0, 0]
    c_err = k[:2, 2] - t[:2, 2]
    return {"seed": seed, "views": cal.views, "found": res.found, "rms_px": cal.rms_px,
            "f_true": t[0, 0], "f_err_pct": 100 * f_err / t[0, 0],
            "pp_err_px": float(np.hypot(*c_err)),
            "z_f": abs(f_err) / cal.sigma["fx"],
            "z_cx": abs(c_err[0]) / cal.sigma["cx"], "z_cy": abs(c_err[1]) / cal.sigma["cy"],
            "k1_true": plan.camera.distortion[0], "k1": cal.camera.distortion[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--views", type=int, default=40)
    ap.add_argument("--size", default="1280x720")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    rows = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, args.seeds + 1):
            r = one_seed(seed, args.views, width, height, Path(tmp))
            rows.append(r)
            print(f"seed {seed:2d}: {r['found']:2d}/{args.views} views, rms {r['rms_px']:.3f} px,"
                  f" f {r['f_true']:.1f} px err {r['f_err_pct']:+.3f} % ({r['z_f']:.1f} σ), "
                  f"principal point err {r['pp_err_px']:.2f} px ({r['z_cx']:.1f}, "
                  f"{r['z_cy']:.1f} σ), k1 {r['k1_true']:+.3f} -> {r['k1']:+.3f}", flush=True)
    f = np.abs([r["f_err_pct"] for r in rows])
    pp = np.array([r["pp_err_px"] for r in rows])
    z = np.array([[r["z_f"], r["z_cx"], r["z_cy"]] for r in rows]).ravel()
    print(f"\n{len(rows)} seeds, {width}x{height}, {args.views} poses each "
          f"({time.perf_counter() - t0:.0f} s)")
    print(f"focal length error: median {np.median(f):.3f} %, max {f.max():.3f} % "
          f"(target 0.3 %)")
    print(f"principal point error: median {np.median(pp):.2f} px, max {pp.max():.2f} px "
          f"(target 2 px)")
    print(f"|error| / stated σ (fx, cx, cy): median {np.median(z):.2f}, "
          f"{100 * np.mean(z <= 1):.0f} % within 1σ, {100 * np.mean(z <= 2):.0f} % within 2σ")


if __name__ == "__main__":
    main()

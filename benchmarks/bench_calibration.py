"""Accuracy of `annotate calibrate` on simulated ChArUco footage, against the exact camera.

For each seed, `simulate calibration` draws a camera (60-75 deg field, principal point up to
2 % off centre, k1 in [-0.3, -0.05]) and films the board charuco:9x6:0.04:0.03 at --views
poses (H.264, one pose a frame); `annotate calibrate` then calibrates from the video. Printed
per seed and over all seeds: the focal length's error (%), the principal point's error (px),
and each error over the σ the calibration stated (|error| / σ; a σ that covers the errors
gives about 68 % below 1 and 95 % below 2).

    python benchmarks/bench_calibration.py [--seeds 10] [--views 40] [--size 1280x720]

With ``--video S`` it is the lab's workflow instead, end to end. For each seed a lens is drawn
around the ``hd`` preset's overhead camera (f 1150 px +- 4 %, principal point up to 1 % off
the preset's, k1 in [-0.2, -0.06], k2 = 0.3 k1^2, p1 p2 up to 1e-3: a TOML file of
``[overhead]`` values); ``simulate calibration --video-s S --preset hd --config`` films the
board by hand through that camera (1920x1080, 30 fps, its exposure's motion blur, noise and
compression); ``annotate calibrate --every E`` writes the camera file from the video; then
``simulate experiment --preset hd --config`` (the same lens, ``--throws`` throws) is annotated
twice on the same footage, ``annotate bounces --camera`` with the calibrated file and with
the simulator's exact one (``--audio off``: the times from the video alone, where the camera
matters; ``--readout 0`` for both: a calibration says nothing of the shutter, and without a
stated readout annotate would widen and shift the calibrated run's times, not the camera).
Printed per seed and pooled: the focal and principal point errors, each run's floor and time
RMS against the truth and % of errors within 2σ, and the paired difference: the RMS of the
per-bounce position and time differences between the two runs. Renders and each seed's
figures are cached in ``--dir`` (never the repository; ``--again`` measures again), so that
seeds can run in parallel processes and one last run prints them all::

    nice python benchmarks/bench_calibration.py --video 30 --seeds 10 --throws 1
    (in parallel: --seeds 1-5 and --seeds 6-10, then --seeds 10 prints all)
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from clirun import parse_seeds, run_tool

from annotate.calibrate import calibrate_footage, charuco_finder
from hitme.camerafile import load_camera
from simulate.calibration import plan_footage, write_footage

BOARD = "charuco:9x6:0.04:0.03"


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


def _lens_toml(seed: int, path: Path) -> Path:
    """A lens around the hd preset's overhead camera, as a scene TOML file."""
    rng = np.random.default_rng(1000 + seed)
    k1 = rng.uniform(-0.2, -0.06)
    p = rng.uniform(-1e-3, 1e-3, 2)
    off = (6.0 + rng.uniform(-19.2, 19.2), -4.0 + rng.uniform(-10.8, 10.8))
    path.write_text("[overhead]\n"
                    f"focal_px = {1150.0 * rng.uniform(0.96, 1.04):.3f}\n"
                    f"principal_offset_px = [{off[0]:.3f}, {off[1]:.3f}]\n"
                    f"distortion = [{k1:.5f}, {0.3 * k1 ** 2:.5f}, {p[0]:.6f}, {p[1]:.6f}, 0.0]\n")
    return path


def _errors(bounces: Path, truth: Path) -> pd.DataFrame:
    """Each found bounce matched to the true one (times within 50 ms): errors and σ."""
    b, t = pd.read_csv(bounces), pd.read_csv(truth)
    rows = []
    for _, r in b.iterrows():
        k = int(np.argmin(np.abs(t["t_s"] - r["t_s"])))
        if abs(t["t_s"][k] - r["t_s"]) <= 0.05:
            rows.append({"truth": k, "t_s": r["t_s"], "x_m": r["x_m"], "y_m": r["y_m"],
                         "et": r["t_s"] - t["t_s"][k], "ex": r["x_m"] - t["x_m"][k],
                         "ey": r["y_m"] - t["y_m"][k], "st": r["sigma_t_s"],
                         "sx": r["sigma_x_m"], "sy": r["sigma_y_m"]})
    return pd.DataFrame(rows).drop_duplicates("truth")


def _run_figures(e: pd.DataFrame, n_found: int, n_true: int) -> dict:
    z = np.abs(np.concatenate([e["et"] / e["st"], e["ex"] / e["sx"], e["ey"] / e["sy"]]))
    return {"found": len(e), "missed": n_true - len(e), "spurious": n_found - len(e),
            "floor_mm": 1e3 * float(np.sqrt(np.mean(e["ex"] ** 2 + e["ey"] ** 2))),
            "time_ms": 1e3 * float(np.sqrt(np.mean(e["et"] ** 2))),
            "within_2sigma_pct": 100 * float(np.mean(z <= 2)), "n_z": len(z)}


def video_seed(seed: int, args, root: Path) -> dict:
    """One seed of ``--video``: film, calibrate, render the experiment, annotate it twice."""
    lens = _lens_toml(seed, root / f"lens{seed}.toml")
    calib, exp = root / f"video{seed}", root / f"exp{seed}"
    if not (calib / "board.mp4").exists():
        run_tool("simulate.cli", ["calibration", "-o", calib, "--seed", seed, "--video-s",
                                  args.video, "--preset", "hd", "--config", lens, "--force"])
    cam = root / f"cam{seed}.yaml"
    doc = json.loads(run_tool("annotate.cli", ["calibrate", calib / "board.mp4", "--board",
                                               BOARD, "--every", args.every, "-o", cam,
                                               "--force", "--json"]))
    if not (exp / "scene.json").exists():
        run_tool("simulate.cli", ["experiment", "-o", exp, "--preset", "hd", "--config", lens,
                                  "--seed", seed, "--throws", args.throws, "--force"])
    true_cam, got = load_camera(exp / "overhead_camera.yaml"), load_camera(cam)
    assert np.allclose(true_cam.camera_matrix, load_camera(calib / "camera_true.yaml")
                       .camera_matrix), "the board video and the experiment differ in camera"
    k, t = got.camera_matrix, true_cam.camera_matrix
    row = {"seed": seed, "searched": doc["searched"], "found": doc["found"],
           "views": doc["views"], "rms_px": doc["rms_px"], "f_true": t[0, 0],
           "f_err_pct": 100 * (k[0, 0] - t[0, 0]) / t[0, 0],
           "pp_err_px": float(np.hypot(*(k[:2, 2] - t[:2, 2])))}
    truth = exp / "truth_bounces.csv"
    n_true = len(pd.read_csv(truth))
    runs = {}
    for name, camera in (("calibrated", cam), ("exact", exp / "overhead_camera.yaml")):
        out = root / f"b_{name}{seed}.csv"
        run_tool("annotate.cli", ["bounces", exp / "overhead.mp4", "--grid", exp / "grid.json",
                                  "--camera", camera, "-o", out, "--force", "--audio", "off",
                                  "--readout", "0"])
        runs[name] = _errors(out, truth)
        for key, v in _run_figures(runs[name], len(pd.read_csv(out)), n_true).items():
            row[f"{name}_{key}"] = v
    both = runs["calibrated"].merge(runs["exact"], on="truth", suffixes=("_c", "_e"))
    row["paired"] = len(both)
    row["diff_xy_mm"] = 1e3 * float(np.sqrt(np.mean((both["x_m_c"] - both["x_m_e"]) ** 2
                                                    + (both["y_m_c"] - both["y_m_e"]) ** 2)))
    row["diff_t_ms"] = 1e3 * float(np.sqrt(np.mean((both["t_s_c"] - both["t_s_e"]) ** 2)))
    return row


def _pooled_rms(df: pd.DataFrame, col: str, weight: str) -> float:
    return float(np.sqrt(np.sum(df[col] ** 2 * df[weight]) / df[weight].sum()))


def video_main(args) -> None:
    root = args.dir
    root.mkdir(parents=True, exist_ok=True)
    rows, t0 = [], time.perf_counter()
    for seed in _seeds(args.seeds):
        cached = root / f"row{seed}.json"  # a seed measured by an earlier (parallel) run
        if cached.exists() and not args.again:
            r = json.loads(cached.read_text())
        else:
            r = video_seed(seed, args, root)
            cached.write_text(json.dumps(r))
        rows.append(r)
        print(f"seed {seed:2d}: {r['views']}/{r['found']}/{r['searched']} views, rms "
              f"{r['rms_px']:.3f} px, f {r['f_true']:.1f} px err {r['f_err_pct']:+.3f} %, pp "
              f"err {r['pp_err_px']:.2f} px | floor {r['calibrated_floor_mm']:.2f} / "
              f"{r['exact_floor_mm']:.2f} mm, time {r['calibrated_time_ms']:.2f} / "
              f"{r['exact_time_ms']:.2f} ms, 2σ {r['calibrated_within_2sigma_pct']:.0f} / "
              f"{r['exact_within_2sigma_pct']:.0f} % (calibrated / exact), {r['paired']} paired:"
              f" Δxy {r['diff_xy_mm']:.2f} mm, Δt {r['diff_t_ms']:.2f} ms", flush=True)
    df = pd.DataFrame(rows)
    f, pp = df["f_err_pct"].abs(), df["pp_err_px"]
    print(f"\n{len(df)} seeds, a {args.video:g} s 1920x1080 board video each (one frame in "
          f"{args.every} searched), hd experiments of {args.throws} throw(s) "
          f"({time.perf_counter() - t0:.0f} s)")
    print(f"focal length error: median {f.median():.3f} %, max {f.max():.3f} % (target 0.3 %)")
    print(f"principal point error: median {pp.median():.2f} px, max {pp.max():.2f} px "
          "(target 2 px)")
    for name in ("calibrated", "exact"):
        n = df[f"{name}_found"]
        z = np.sum(df[f"{name}_within_2sigma_pct"] * df[f"{name}_n_z"]) / df[f"{name}_n_z"].sum()
        print(f"annotate bounces --camera {name:10s}: {n.sum()} found, "
              f"{df[f'{name}_missed'].sum()} missed, {df[f'{name}_spurious'].sum()} spurious; "
              f"floor RMS {_pooled_rms(df, f'{name}_floor_mm', f'{name}_found'):.2f} mm, time "
              f"RMS {_pooled_rms(df, f'{name}_time_ms', f'{name}_found'):.2f} ms, "
              f"{z:.0f} % within 2σ")
    d = df["calibrated_floor_mm"] - df["exact_floor_mm"]
    print(f"calibrated minus exact floor RMS, per seed: median {d.median():+.2f}, max "
          f"|{d.abs().max():.2f}| mm")
    print(f"paired per-bounce difference (calibrated vs exact, same footage, "
          f"{df['paired'].sum()} bounces): position RMS "
          f"{_pooled_rms(df, 'diff_xy_mm', 'paired'):.2f} mm, time RMS "
          f"{_pooled_rms(df, 'diff_t_ms', 'paired'):.2f} ms")


def _seeds(text: str) -> list[int]:
    """``--seeds``: ``N`` alone is seeds 1 to N (this benchmark's old meaning), else
    :func:`clirun.parse_seeds`."""
    return list(range(1, int(text) + 1)) if text.isdigit() else parse_seeds(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", default="10", help="N (1 to N), A-B or a,b,c")
    ap.add_argument("--views", type=int, default=40)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--video", type=float, default=None,
                    help="Seconds of hand-held board video per seed (the lab's workflow)")
    ap.add_argument("--every", type=int, default=3, help="With --video: frames searched")
    ap.add_argument("--throws", type=int, default=1, help="With --video: throws filmed")
    ap.add_argument("--again", action="store_true",
                    help="With --video: measure seeds already measured in --dir again")
    ap.add_argument("--dir", type=Path,
                    default=Path(tempfile.gettempdir()) / "hitme-bench-calibration")
    args = ap.parse_args()
    if args.video is not None:
        video_main(args)
        return
    width, height = (int(v) for v in args.size.split("x"))
    rows = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in _seeds(args.seeds):
            r = one_seed(seed, args.views, width, height, Path(tmp))
            rows.append(r)
            print(f"seed {seed:2d}: {r['found']:2d}/{args.views} views, rms {r['rms_px']:.3f} px,"
                  f" f {r['f_true']:.1f} px err {r['f_err_pct']:+.3f} % ({r['z_f']:.1f} σ), "
                  f"principal point err {r['pp_err_px']:.2f} px ({r['z_cx']:.1f}, "
                  f"{r['z_cy']:.1f} σ), k1 {r['k1_true']:+.3f} -> {r['k1']:+.3f}", flush=True)
    print(f"\n{len(rows)} seeds, {width}x{height}, {args.views} poses each "
          f"({time.perf_counter() - t0:.0f} s)")
    print(summary(rows))


def summary(rows: list[dict]) -> str:
    """The pooled figures of :func:`one_seed`'s rows against the issue's targets."""
    f = np.abs([r["f_err_pct"] for r in rows])
    pp = np.array([r["pp_err_px"] for r in rows])
    z = np.array([[r["z_f"], r["z_cx"], r["z_cy"]] for r in rows]).ravel()
    return (f"focal length error: median {np.median(f):.3f} %, max {f.max():.3f} % "
            f"(target 0.3 %)\n"
            f"principal point error: median {np.median(pp):.2f} px, max {pp.max():.2f} px "
            f"(target 2 px)\n"
            f"|error| / stated σ (fx, cx, cy): median {np.median(z):.2f}, "
            f"{100 * np.mean(z <= 1):.0f} % within 1σ, {100 * np.mean(z <= 2):.0f} % within 2σ")


if __name__ == "__main__":
    main()

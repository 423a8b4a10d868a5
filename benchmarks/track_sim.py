"""Measure the tracker on simulator footage against its exact truth (issue 8).

For each experiment folder written by ``simulate experiment`` this runs ``track`` in several
configurations on ``webcam.mp4`` and compares ``run.csv`` with ``truth_trajectory.csv``
(camera = webcam), the truth evaluated at the tracker's own timestamps by interpolation (within
one throw) and converted to frame P with the webcam's pose. Errors are reported per range band
(distance from the camera: near < 1.5 m, medium 1.5-2.5 m — the paper's band — far > 2.5 m).

    python benchmarks/track_sim.py train EXP_DIR... -o track/data/yellow_ball.npz
    python benchmarks/track_sim.py measure EXP_DIR... [--histogram FILE] [--json]
    python benchmarks/track_sim.py truth-csv EXP_DIR -o truth.csv   # for `report compare`

``truth-csv`` writes the webcam rows of ``truth_trajectory.csv`` in the ``truth.csv`` contract
(frame G, the simulator's exact truth, so every sigma is 0), so that ``report compare`` scores
``run.csv`` against the same truth as ``measure`` does.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from hitme.camera import CameraModel, cv_to_paper
from hitme.camerafile import load_camera
from track.histogram import load_histogram, save_histogram, train_histogram
from track.pinhole import PositionModel
from track.pipeline import FilterKind, TrackerConfig, track_video
from track.tracker import VelocitySource
from track.video import read_frames

BANDS = (("near", 0.0, 1.5), ("medium", 1.5, 2.5), ("far", 2.5, np.inf))

CONFIGS = {
    "paper (eq. 9)": TrackerConfig(),
    "paper, undistorted": TrackerConfig(position_model=PositionModel.UNDISTORTED),
    "gravity": TrackerConfig(filter=FilterKind.GRAVITY),
    "gravity, undistorted": TrackerConfig(filter=FilterKind.GRAVITY,
                                          position_model=PositionModel.UNDISTORTED),
    "gravity + RTS, undistorted": TrackerConfig(
        filter=FilterKind.GRAVITY, smooth=True, position_model=PositionModel.UNDISTORTED),
    "paper + RTS (eq. 9)": TrackerConfig(smooth=True),
    "paper, filter velocity": TrackerConfig(velocity=VelocitySource.FILTER),
}


def load_truth(exp: Path) -> tuple[CameraModel, pd.DataFrame, dict]:
    """Webcam camera, the webcam truth in frame P (columns t_s, x..vz, throw, frame), scene."""
    camera = load_camera(exp / "webcam_camera.yaml")
    scene = json.loads((exp / "scene.json").read_text())
    truth = pd.read_csv(exp / "truth_trajectory.csv")
    truth = truth[truth["camera"] == "webcam"].sort_values("t_camera_s")
    R, t = camera.rotation(), camera.tvec
    p_g = truth[["x_m", "y_m", "z_m"]].to_numpy()
    v_g = truth[["vx_mps", "vy_mps", "vz_mps"]].to_numpy()
    p = cv_to_paper(p_g @ R.T + t)
    v = cv_to_paper(v_g @ R.T)
    out = pd.DataFrame({"t_s": truth["t_camera_s"].to_numpy(), "x_m": p[:, 0], "y_m": p[:, 1],
                        "z_m": p[:, 2], "vx_mps": v[:, 0], "vy_mps": v[:, 1], "vz_mps": v[:, 2],
                        "throw": truth["throw"].to_numpy(), "frame": truth["frame"].to_numpy()})
    return camera, out, scene


def truth_at(truth: pd.DataFrame, t_s: np.ndarray) -> pd.DataFrame:
    """Truth interpolated at times ``t_s`` within a throw; NaN outside every throw."""
    cols = ["x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"]
    out = np.full((len(t_s), len(cols)), np.nan)
    for _, g in truth.groupby("throw"):
        tt = g["t_s"].to_numpy()
        inside = (t_s >= tt[0] - 1e-9) & (t_s <= tt[-1] + 1e-9)
        for j, c in enumerate(cols):
            out[inside, j] = np.interp(t_s[inside], tt, g[c].to_numpy())
    return pd.DataFrame(out, columns=cols)


def ball_mask(camera: CameraModel, p_paper: np.ndarray, ball_diameter_m: float, shrink_px: float = 1.5):
    from hitme.camera import paper_to_cv

    outline = camera.sphere_outline_px(paper_to_cv(p_paper), ball_diameter_m / 2)
    centre = outline.mean(axis=0)
    outline = centre + (outline - centre) * (1 - shrink_px / np.linalg.norm(outline - centre, axis=1,
                                                                          keepdims=True))
    mask = np.zeros((camera.height, camera.width), np.uint8)
    cv2.fillPoly(mask, [np.round(outline).astype(np.int32)], 255)
    return mask


def train(exps: list[Path], out: Path, every: int) -> None:
    images, masks = [], []
    for exp in exps:
        camera, truth, scene = load_truth(exp)
        d = float(scene["ball_diameter_m"])
        by_frame = truth.set_index("frame")
        for f in read_frames(exp / "webcam.mp4", step=every):
            if f.index not in by_frame.index:
                continue
            p = by_frame.loc[f.index, ["x_m", "y_m", "z_m"]].to_numpy(float)
            m = ball_mask(camera, p, d)
            if m.sum() / 255 < 150 or m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any():
                continue
            images.append(f.image_bgr)
            masks.append(m)
    hist = train_histogram(images, masks, meta={
        "source": "simulator webcam footage with masks from the exact truth",
        "experiments": [f"simulate experiment --preset {json.loads((e / 'scene.json').read_text())['preset']}"
                        f" --seed {json.loads((e / 'scene.json').read_text())['seed']}" for e in exps],
        "frames": len(images)})
    save_histogram(out, hist)
    print(f"wrote {out}: {len(images)} frames, check threshold {hist.check_threshold:.3f}, "
          f"training distances {hist.training_distances.mean():.3f} ± "
          f"{hist.training_distances.std():.3f}")


def errors(run: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    tr = truth_at(truth, run["t_s"].to_numpy())
    ok = tr["x_m"].notna().to_numpy()
    p = run[["x_m", "y_m", "z_m"]].to_numpy()[ok]
    v = run[["vx_mps", "vy_mps", "vz_mps"]].to_numpy()[ok]
    tp = tr[["x_m", "y_m", "z_m"]].to_numpy()[ok]
    tv = tr[["vx_mps", "vy_mps", "vz_mps"]].to_numpy()[ok]
    return pd.DataFrame({"range_m": np.linalg.norm(tp, axis=1),
                         "pos_err_m": np.linalg.norm(p - tp, axis=1),
                         "vel_err_mps": np.linalg.norm(v - tv, axis=1)})


def summarise(err: pd.DataFrame) -> dict:
    out = {}
    for name, lo, hi in (*BANDS, ("all", 0.0, np.inf)):
        e = err[(err["range_m"] >= lo) & (err["range_m"] < hi)]
        out[name] = {"n": len(e),
                     "position_error_m": float(e["pos_err_m"].mean()) if len(e) else None,
                     "var_position_error": float(e["pos_err_m"].var()) if len(e) > 1 else None,
                     "velocity_error_mps": float(e["vel_err_mps"].mean()) if len(e) else None,
                     "var_velocity_error": float(e["vel_err_mps"].var()) if len(e) > 1 else None,
                     "median_velocity_error_mps": float(e["vel_err_mps"].median()) if len(e) else None}
    return out


def measure(exps: list[Path], histogram: Path, names: list[str]) -> dict:
    hist = load_histogram(histogram)
    results = {}
    for name in names:
        cfg = CONFIGS[name]
        errs, frames, truth_frames = [], 0, 0
        for exp in exps:
            camera, truth, scene = load_truth(exp)
            cfg_e = TrackerConfig(**{**cfg.__dict__, "ball_diameter_m": float(scene["ball_diameter_m"])})
            res = track_video(exp / "webcam.mp4", hist, cfg_e, camera, allow_empty=True)
            errs.append(errors(res.run, truth))
            frames += res.summary["frames_with_ball"]
            truth_frames += len(truth)
        err = pd.concat(errs, ignore_index=True)
        results[name] = {"frames_with_ball": frames, "truth_frames": truth_frames,
                         "bands": summarise(err)}
    return results


def truth_csv(exp: Path, out: Path) -> None:
    from hitme.fileio import check_writable, write_csv_atomic
    from hitme.schemas import TRUTH_COLUMNS

    truth = pd.read_csv(exp / "truth_trajectory.csv")
    truth = truth[truth["camera"] == "webcam"].sort_values("t_s")
    for c in TRUTH_COLUMNS:
        if c.startswith("sigma_"):
            truth[c] = 0.0
    write_csv_atomic(check_writable(out), truth[list(TRUTH_COLUMNS)])
    print(f"wrote {out}: {len(truth)} rows")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("exps", nargs="+", type=Path)
    t.add_argument("-o", "--output", type=Path, required=True)
    t.add_argument("--every", type=int, default=3)
    c = sub.add_parser("truth-csv")
    c.add_argument("exp", type=Path)
    c.add_argument("-o", "--output", type=Path, required=True)
    m = sub.add_parser("measure")
    m.add_argument("exps", nargs="+", type=Path)
    m.add_argument("--histogram", type=Path,
                   default=Path(__file__).resolve().parents[1] / "track/data/yellow_ball.npz")
    m.add_argument("--configs", nargs="*", default=list(CONFIGS))
    m.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.cmd == "train":
        train(a.exps, a.output, a.every)
        return 0
    if a.cmd == "truth-csv":
        truth_csv(a.exp, a.output)
        return 0
    res = measure(a.exps, a.histogram, a.configs)
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"{'configuration':30s} {'band':7s} {'n':>5s} {'pos err m':>10s} {'var':>8s} "
          f"{'vel err m/s':>12s} {'var':>9s} {'median':>8s}")
    for name, r in res.items():
        for band, s in r["bands"].items():
            if not s["n"]:
                continue
            print(f"{name:30s} {band:7s} {s['n']:5d} {s['position_error_m']:10.3f} "
                  f"{(s['var_position_error'] or 0):8.4f} {s['velocity_error_mps']:12.3f} "
                  f"{(s['var_velocity_error'] or 0):9.3f} {s['median_velocity_error_mps']:8.3f}")
        print(f"{'':30s} detected {r['frames_with_ball']} of {r['truth_frames']} truth frames")
    paper = res.get("paper (eq. 9)", {}).get("bands", {}).get("all", {}).get("velocity_error_mps")
    for name in ("gravity", "gravity, undistorted", "gravity + RTS, undistorted"):
        g = res.get(name, {}).get("bands", {}).get("all", {}).get("velocity_error_mps")
        if paper and g:
            print(f"velocity error, paper / {name}: {paper / g:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())

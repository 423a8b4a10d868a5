"""Accuracy, honesty of the error bars and speed of ``annotate bounces`` on simulated footage.

For each seed, ``simulate experiment --preset hd`` (1920x1080, 30 fps, tilted near-overhead
camera with radial and tangential distortion, motion blur, sensor noise, lighting gradient,
H.264, frame-time jitter and drops, air drag, the ball held before release) is generated
once into ``--dir`` (default under /tmp, never the repository) and reused. Each video is
annotated with and without ``--camera`` and compared with ``truth_bounces.csv``:

- bounce floor-point RMS error (mm) and time RMS error (ms), missed and spurious bounces; the
  time error also before the audio refinement (the hd preset has impact sounds);
- the fraction of errors within 2 sigma of the reported sigmas, per component, and the
  RMS of their z-scores; the delay the video-only times show (``delay_allowances``) and each
  session's median time error, which the estimated audio offset carries into all its refined
  times (``session_offsets``);
- speed: the whole command (a subprocess, as a user runs it) against merely decoding the
  same file with PyAV to numpy (a subprocess too), measured side by side, alternating,
  ``--repeats`` times each; per seed the ratio of the medians, then the median over seeds;
  in wall time and in CPU time (user + system over all threads: on a machine other
  processes load, the wall times stretch by what they take, the CPU times much less).
  The project's modules are byte-compiled first, as an installed copy is (this machine sets
  PYTHONDONTWRITEBYTECODE, which would otherwise make every run compile them again);
- ``--against TREE``: the command of another checkout (``TREE`` on ``PYTHONPATH``: e.g.
  ``git worktree add /tmp/base <commit>``) timed in the same rotation, its ratios beside;
- ``--blas-threads N``: the command with its BLAS on N threads too, in the same rotation (the
  console scripts run it on one, ``hitme.entry.BLAS_THREADS``);
- ``--long``: the same on one longer session (20 throws, about 45 s), where the fixed costs
  (Python's imports of scipy.optimize and the rest) weigh less;
- ``--breakdown``: where the command's time goes (imports, frame pass, fits), in-process;
- ``--residuals``: where the errors come from (``detection_truth.py``): every detection
  against the exact image of the true ball, and each throw refitted on exact observations,
  on exact ones plus white noise of the detections' own scatter, and on the real detections;
  and the pull along the ball's lit side per throw against ``FitConfig``'s three-part model
  (``detection_truth.lit_model``);
- ``--lit-table DIR`` (with ``--residuals``): the per-throw pulls written to
  ``DIR/hd[-light-X-Y-Z][-crfN].csv``; ``python benchmarks/detection_truth.py DIR/*.csv``
  pools the scenes' tables (this benchmark's, ``bench_rolling_shutter.py``'s and
  ``bench_selfcal.py``'s) into the model's coefficients;
- ``--light X,Y,Z``, ``--crf N``: the same scenes with the light turned (the detections'
  pull along the ball's lit side grows with the light's angle from the camera's view) or
  the overhead video compressed harder or softer (the detections' delay along the motion
  follows the compression), each in a ``--dir`` of its own;
- ``--flights``: are consecutive bounces' errors as correlated as the fit's joint covariance
  says? The errors of (t, x, y) differences of consecutive bounces (what a flight's velocity
  depends on) against their sigma with the fit's cross-covariance and without it (the bounces
  independent, as ``bounces.csv`` states them); and the end-to-end check: ``estimate``'s truth
  from the annotated bounces (centre at D/2, the drag annotate measured) against the
  simulator's true trajectory at the overhead frames, z-scores of position and velocity.

Usage::

    .venv/bin/python benchmarks/bench_annotate.py --seeds 1-10 [--dir /tmp/hitme-bench-annotate]
    .venv/bin/python benchmarks/bench_annotate.py --seeds 1-3 --long --breakdown
    .venv/bin/python benchmarks/bench_annotate.py --seeds 1-10 --no-timing --residuals \
        [--lit-table /tmp/hitme-lit]
    .venv/bin/python benchmarks/bench_annotate.py --seeds 1-4 --no-timing --residuals \
        --light 0.4,0.3,1 --dir /tmp/hitme-bench-light     # or --crf 30: its own --dir
"""

from __future__ import annotations

import argparse
import compileall
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import detection_truth
import numpy as np
import pandas as pd
from clirun import (
    CHEAP_WEBCAM,
    add_lit_table_option,
    add_variant_options,
    ensure_experiment,
    lit_table_path,
    parse_seeds,
    variant_toml,
)

from annotate.pipeline import AnnotateConfig, annotate_bounces

BIN = Path(sys.executable).parent


def match(bounces: pd.DataFrame, truth: pd.DataFrame, tol_s: float = 0.05):
    """Pair each annotated bounce with the nearest true one.

    Returns errors (M, 3) of (t, x, y), their z-scores (M, 3), the video-only time errors,
    z-scores and sigmas (M, 3) (the same as the first columns when the video has no audio),
    missed and spurious counts.
    """
    used: set[int] = set()
    errs, zs, spurious, video_only = [], [], 0, []
    tt = truth["t_s"].to_numpy()
    for _, r in bounces.iterrows():
        j = int(np.argmin(np.abs(tt - r.t_s)))
        if abs(tt[j] - r.t_s) > tol_s or j in used:
            spurious += 1
            continue
        used.add(j)
        e = np.array([r.t_s - tt[j], r.x_m - truth.x_m.iloc[j], r.y_m - truth.y_m.iloc[j]])
        errs.append(e)
        zs.append(e / np.array([r.sigma_t_s, r.sigma_x_m, r.sigma_y_m]))
        audio = "t_video_s" in bounces
        dt = (r.t_video_s if audio else r.t_s) - tt[j]
        s_v = r.sigma_t_video_s if audio else r.sigma_t_s
        video_only.append([dt, dt / s_v, s_v])
    return (np.array(errs).reshape(-1, 3), np.array(zs).reshape(-1, 3),
            np.array(video_only).reshape(-1, 3),
            len(tt) - len(used), spurious)


def rms_z(z: np.ndarray, tv: np.ndarray, sessions: int) -> str:
    """The RMS of the z-scores (1 for honest sigmas) of t, the video-only t, x and y: the finer
    check beside the within-2-sigma fractions. With audio every bounce of a session shares the
    estimated offset's error, so its times are about one draw per session: ``sessions``."""
    def r(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.square(a)))) if len(a) else float("nan")
    return (f"rms z: t {r(z[:, 0]):.2f} ({sessions} sessions), video only {r(tv[:, 1]):.2f}, "
            f"x {r(z[:, 1]):.2f}, y {r(z[:, 2]):.2f}")


def delay_allowances(tv: np.ndarray) -> str:
    """What the video-only times say of ``FitConfig``'s delay allowances (``tv`` as
    :func:`match` returns it, pooled over sessions): the per-bounce allowance that would make
    their rms z 1, each sigma with ``detection_lag_s`` taken out and the allowance put in
    (method of moments; 0 when the rest already covers them: ``detection_lag_s`` is sized
    for the worst scenes), and their mean error with its standard error, 3-sigma outliers
    left out (``common_lag_s``: the part every bounce shares)."""
    from scipy.optimize import brentq

    from annotate.fitconfig import FitConfig

    cfg = FitConfig()
    dt, s_v = tv[:, 0], tv[:, 2]
    s0 = np.sqrt(np.maximum(s_v**2 - cfg.detection_lag_s**2, 0.0))

    def excess(a: float) -> float:
        return float(np.mean(dt**2 / (s0**2 + a**2))) - 1.0

    need = brentq(excess, 0.0, 0.05) if len(dt) and excess(0.0) > 0 else 0.0
    ok = np.abs(dt) < 3 * s_v
    late, se = ((float(np.mean(dt[ok])), float(np.std(dt[ok]) / np.sqrt(ok.sum())))
                if ok.any() else (float("nan"), float("nan")))
    return (f"video-only times: the per-bounce delay allowance for rms z 1 {1e3 * need:.2f} ms "
            f"(detection_lag_s {1e3 * cfg.detection_lag_s:.2f}); mean error "
            f"{1e3 * late:+.2f} +- {1e3 * se:.2f} ms, {ok.sum()} of {len(dt)} within 3 sigma "
            f"(common_lag_s {1e3 * cfg.common_lag_s:.2f})")


def session_offsets(errors: list[np.ndarray], zs: list[np.ndarray] | None = None) -> str:
    """Each session's median time error (``errors``: one (M, 3) array of (t, x, y) errors per
    session): with audio, what the estimated offset carries into every refined time of the
    session, so the refined times' error is about one draw per session; their mean (the delay
    every bounce shares: ``common_lag_s`` allows for it) and spread over the sessions.

    With the sessions' z-scores ``zs`` (the same shapes) also each session's draw against its
    median sigma of t: how many of the sessions are within 2 sigma and the rms of those z, the
    check the refined times' within-2-sigma fraction stands for, counted in the independent
    draws it rests on. With honest sigmas all of N sessions are within 2 sigma with
    probability 0.954^N (63 % for 10, 25 % for 30), so a whole session count there is no
    sign of caution on its own; the rms z is (:func:`session_calibration`)."""
    med = np.array([np.median(e[:, 0]) for e in errors if len(e)])
    if not len(med):
        return "sessions' median time error: no bounces"
    sd = float(np.std(med, ddof=1)) if len(med) > 1 else float("nan")
    line = (f"sessions' median time error (with audio: each session's refined times share it): "
            f"mean {1e3 * np.mean(med):+.2f} ms, sd {1e3 * sd:.2f} ms over {len(med)} sessions")
    if zs is None:
        return line
    z = session_calibration(errors, zs)
    return (f"{line}; against each session's median sigma of t {np.sum(np.abs(z) < 2)} of "
            f"{len(z)} within 2 sigma, rms z {np.sqrt(np.mean(z**2)):.2f}")


def session_calibration(errors: list[np.ndarray], zs: list[np.ndarray]) -> np.ndarray:
    """Each session's median time error over its median sigma of t (the sigmas recovered as
    ``|e| / |z|`` from the errors and z-scores of its bounces; sessions without a bounce whose
    sigma that gives are left out): one z per session, the independent draws that the refined
    times of a session with an estimated audio offset share. The median sigma holds each
    refined time's own part too (the onset's, at least 0.1 ms, beside the 0.3-0.45 ms the
    session shares), so these z are low by a few per cent."""
    out = []
    for e, z in zip(errors, zs, strict=True):
        if not len(e):
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            sigma = np.abs(e[:, 0]) / np.abs(z[:, 0])
        sigma = sigma[np.isfinite(sigma) & (sigma > 0)]
        if len(sigma):
            out.append(float(np.median(e[:, 0])) / float(np.median(sigma)))
    return np.array(out)


def ensure_seed(root: Path, seed: int, throws: int | None = None, light=None,
                crf: int | None = None) -> Path:
    """The hd footage of ``seed``: the preset as it is, or with the light turned toward
    ``light`` and the overhead CRF ``crf`` (clirun.variant_toml; the webcam cheap)."""
    d = root / (f"hd{seed}" if throws is None else f"hd{seed}-{throws}throws")
    variant = None if light is None and crf is None else variant_toml(CHEAP_WEBCAM, light, crf)
    return ensure_experiment(d, "hd", seed, throws, variant)


def timed(cmd: list[str], env: dict | None = None) -> tuple[float, float]:
    """Wall time and CPU time (user + system, all its threads) of a subprocess, s."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def speed(d: Path, repeats: int, against: Path | None = None,
          blas_threads: int | None = None) -> dict:
    """Median wall and CPU times of decoding ``d``'s video and of annotating it,
    alternating. The CPU times' ratio holds when other processes load the machine, which
    stretch the wall times by whatever they take, differently from run to run. With
    ``against`` (another checkout's tree), the command from that tree too, in the same
    rotation (``against_ratio``, ``against_cpu_ratio``): a change's cost side by side. With
    ``blas_threads``, the command with its BLAS on that many threads too (``blas_ratio``,
    ``blas_cpu_ratio``; the console scripts' own default is ``hitme.entry.BLAS_THREADS``)."""
    video = str(d / "overhead.mp4")
    decode = [sys.executable, "-c",
              "import sys; from hitme.video import decode_only; decode_only(sys.argv[1])", video]
    # Each side timed in the rotation: its environment (None: this one's).
    sides: dict[str, dict | None] = {"dec": None, "cmd": None}
    if against is not None:
        sides["against"] = dict(os.environ, PYTHONPATH=str(against))
    if blas_threads is not None:
        sides["blas"] = dict(os.environ, OPENBLAS_NUM_THREADS=str(blas_threads),
                             MKL_NUM_THREADS=str(blas_threads))
    runs: dict[str, list] = {k: [] for k in sides}
    with tempfile.TemporaryDirectory() as tmp:
        command = [str(BIN / "annotate"), "bounces", video, "--grid", str(d / "grid.json"),
                   "--camera", str(d / "overhead_camera.yaml"), "-o", f"{tmp}/b.csv", "--force"]
        for _ in range(repeats):
            for k, env in sides.items():
                runs[k].append(timed(decode if k == "dec" else command, env))
    wall, cpu = ({k: statistics.median(r[i] for r in v) for k, v in runs.items()} for i in (0, 1))
    out = {"decode_s": wall["dec"], "command_s": wall["cmd"], "ratio": wall["cmd"] / wall["dec"],
           "decode_cpu_s": cpu["dec"], "command_cpu_s": cpu["cmd"],
           "cpu_ratio": cpu["cmd"] / cpu["dec"]}
    for k in sides.keys() - {"dec", "cmd"}:
        out |= {f"{k}_ratio": wall[k] / wall["dec"], f"{k}_cpu_ratio": cpu[k] / cpu["dec"]}
    return out


def breakdown(d: Path) -> str:
    """Where one in-process run of the command's library call spends its time."""
    code = r"""
import sys, time
t0 = time.perf_counter()
import annotate.pipeline as p
from annotate import selection as b
from hitme.video import decode_only
marks = {"imports (without scipy.optimize)": time.perf_counter() - t0}
read, fit = p.read_frames, b.fit_throw
state = {"fit_s": 0.0, "scipy": None}
def frames(path):
    t = time.perf_counter()
    yield from read(path)
    marks["frame pass (decode, ball, tags beside)"] = time.perf_counter() - t
def fit_throw(*a, **k):
    if state["scipy"] is None:
        t = time.perf_counter(); import scipy.optimize; state["scipy"] = time.perf_counter() - t
    t = time.perf_counter(); out = fit(*a, **k); state["fit_s"] += time.perf_counter() - t
    return out
p.read_frames, b.fit_throw = frames, fit_throw
d = sys.argv[1]
t = time.perf_counter()
p.annotate_bounces(p.AnnotateConfig(video=d + "/overhead.mp4", grid=d + "/grid.json",
                                    camera=d + "/overhead_camera.yaml"))
total = time.perf_counter() - t
marks["import scipy.optimize"] = state["scipy"]
marks["bounce fits"] = state["fit_s"]
marks["rest"] = total - sum(v for k, v in marks.items() if not k.startswith("imports"))
t = time.perf_counter(); decode_only(d + "/overhead.mp4")
marks["(decode alone, same process)"] = time.perf_counter() - t
print("; ".join(f"{k} {v:.3f} s" for k, v in marks.items()))
"""
    out = subprocess.run([sys.executable, "-c", code, str(d)], check=True,
                         capture_output=True, text=True)
    return out.stdout.strip()


def flight_differences(res, truth: pd.DataFrame) -> dict[str, list]:
    """z-scores of (dt, dx, dy) between consecutive bounces of each fitted throw.

    sigma from the fit's joint covariance of the two bounces (cross terms included) and from
    their own covariances alone (the bounces independent).
    """
    out: dict[str, list] = {"with the fit's cross-covariance": [], "bounces independent": []}
    tt = truth["t_s"].to_numpy()
    for _, fit in res.fits:
        lay = fit.layout
        K = lay.n_bounces
        C = fit.param_cov[lay.events, lay.events].copy()
        for k in range(K):
            C[lay.event(k), lay.event(k)] = fit.covariance[k]
        j = [int(np.argmin(np.abs(tt - t))) for t in fit.t_s]
        err = np.column_stack([fit.t_s - tt[j], fit.xy_m[:, 0] - truth.x_m.to_numpy()[j],
                               fit.xy_m[:, 1] - truth.y_m.to_numpy()[j]])
        for k in range(K - 1):
            a, b = lay.event(k), lay.event(k + 1)
            d = err[k + 1] - err[k]
            own = np.diag(C[a, a] + C[b, b])
            cross = np.diag(C[a, b] + C[b, a])
            out["with the fit's cross-covariance"].append(d / np.sqrt(own - cross))
            out["bounces independent"].append(d / np.sqrt(own))
    return out


def throw_time_pairs(res, truth: pd.DataFrame) -> tuple[list[float], list[float]]:
    """The video-only bounce times' errors of each fitted throw: the products of every pair of
    its bounces' errors, and the squares (their means' ratio is the errors' correlation
    between the bounces of a throw, what ``annotate.fit.lag_covariance`` rests on)."""
    tt = truth["t_s"].to_numpy()
    pairs, squares = [], []
    for _, fit in res.fits:
        e = np.array([t - tt[int(np.argmin(np.abs(tt - t)))] for t in fit.t_s])
        squares.extend(e**2)
        pairs.extend(e[i] * e[j] for i in range(len(e)) for j in range(i + 1, len(e)))
    return pairs, squares


def truth_z_scores(res, d: Path) -> np.ndarray:
    """z-scores (M, 6) of estimate's truth from ``res``'s bounces at the true overhead frames."""
    from estimate.truth import TruthConfig, estimate_truth

    traj = pd.read_csv(d / "truth_trajectory.csv")
    traj = traj[(traj.camera == "overhead") & (traj.phase == "flight")]
    drag = res.summary["drag"]
    cfg = TruthConfig(centre_height_m=res.summary["diameter_m"] / 2,
                      drag_per_m=max(drag.get("drag_per_m", 0.0), 0.0),
                      drag_sigma_per_m=drag.get("sigma_drag_per_m", 0.0), skip_bad=True)
    out = estimate_truth(res.bounces, config=cfg, rate_hz=1000.0)
    est = out.samples
    # The flights only: the truth's own times, the trajectory's rows inside a flight.
    t_est = est["t_truth_s"].to_numpy()
    keep = (traj.t_s.to_numpy() > t_est.min()) & (traj.t_s.to_numpy() < t_est.max())
    tr = traj[keep]
    j = np.clip(np.searchsorted(t_est, tr.t_s.to_numpy()), 0, len(t_est) - 1)
    close = np.abs(t_est[j] - tr.t_s.to_numpy()) < 5e-4
    cols = ["x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"]
    e = est[cols].to_numpy()[j[close]] - tr[cols].to_numpy()[close]
    s = est[["sigma_" + c for c in cols]].to_numpy()[j[close]]
    return e / s


def _white_px(frames: pd.DataFrame) -> float:
    """The per-axis scatter (px) of the detections about the exact observations."""
    return float(np.sqrt(0.5 * (frames.du.var() + frames.dv.var())))


def residuals(res, d: Path, seed: int, truth: pd.DataFrame, rng: np.random.Generator,
              preset: str = "hd", throws: int | None = None):
    """``detection_truth``'s per-frame table and refit errors for one seed (the experiment
    folder ``d`` made with ``preset`` and ``throws``: :func:`clirun.scene_config`)."""
    obs = detection_truth.exact_observations(d, seed, res, preset, throws)
    frames = detection_truth.frame_residuals(obs, res)
    r0 = float(np.median(np.concatenate([ex.r_px for _, ex, _, _ in obs])))
    bounces = detection_truth.bounce_errors(obs, res, truth, _white_px(frames),
                                            float(frames.ratio.std()) * r0, rng)
    return frames, bounces


def residual_report(folders, preset: str = "hd", throws: int | None = None,
                    readout_s: float | None = None, lit_table: Path | None = None) -> str:
    """``--residuals`` of the benchmarks that do not keep their runs: each experiment folder of
    ``folders`` ``[(seed, d)]`` (made with ``preset`` and ``throws``) annotated in-process with
    its camera file (``readout_s`` as ``--readout``), :func:`residuals`, pooled
    (:func:`residual_summary`, which writes the per-throw pulls to ``lit_table``)."""
    rng = np.random.default_rng(0)
    per_seed = []
    for seed, d in folders:
        res = annotate_bounces(AnnotateConfig(video=d / "overhead.mp4", grid=d / "grid.json",
                                              camera=d / "overhead_camera.yaml",
                                              readout_s=readout_s))
        truth = pd.read_csv(d / "truth_bounces.csv")
        per_seed.append((*residuals(res, d, seed, truth, rng, preset, throws), truth))
    return residual_summary(per_seed, lit_table)


def residual_summary(per_seed: list[tuple[pd.DataFrame, dict, pd.DataFrame]],
                     lit_table: Path | None = None) -> str:
    """``detection_truth.report`` over the seeds' ``(frames, refit errors, truth bounces)``
    (:func:`residuals`): the detection biases' sizes ``FitConfig`` allows for; the per-throw
    pulls along the lit side (``detection_truth.lit_throws``) written to ``lit_table`` when
    given (``--lit-table``)."""
    frames = pd.concat([f for f, _, _ in per_seed], ignore_index=True)
    bounces: dict[str, list] = {}
    for _, b, _ in per_seed:
        for key, errs in b.items():
            bounces.setdefault(key, []).extend(errs)
    throws = detection_truth.lit_throws([f for f, _, _ in per_seed])
    if lit_table is not None:
        lit_table.parent.mkdir(parents=True, exist_ok=True)
        throws.to_csv(lit_table, index=False)
    return detection_truth.report(frames, bounces, _white_px(frames),
                                  detection_truth.contact_bias([(f, t) for f, _, t in per_seed]),
                                  detection_truth.lit_model(throws))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--dir", default=str(Path(tempfile.gettempdir()) / "hitme-bench-annotate"))
    ap.add_argument("--no-timing", action="store_true", help="accuracy only")
    ap.add_argument("--readout", type=float, default=None,
                    help="state the rolling shutter readout, s (0: a global shutter); default: "
                    "the camera file's, estimated from the footage without --camera")
    ap.add_argument("--repeats", type=int, default=3,
                    help="timed runs of each side per seed (alternating; medians)")
    ap.add_argument("--against", type=Path, default=None,
                    help="another checkout's tree: time its command too, in the same rotation")
    ap.add_argument("--blas-threads", type=int, default=None, metavar="N",
                    help="also time the command with its BLAS on N threads, in the same rotation")
    ap.add_argument("--long", action="store_true",
                    help="also time one 20-throw session (seed 21)")
    ap.add_argument("--breakdown", action="store_true",
                    help="print where the command's time goes on the first seed")
    ap.add_argument("--flights", action="store_true",
                    help="check the bounce-to-bounce correlation of the fit's covariance")
    ap.add_argument("--residuals", action="store_true",
                    help="detections against the exact truth, and the refits that split the "
                    "bounce errors into model, noise floor and correlated detection errors")
    add_variant_options(ap)
    add_lit_table_option(ap)
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    for tree in (here, args.against) if args.against else (here,):
        for pkg in ("hitme", "annotate"):
            compileall.compile_dir(Path(tree) / pkg, quiet=1)
    root = Path(args.dir)
    root.mkdir(parents=True, exist_ok=True)
    seeds = parse_seeds(args.seeds)
    rows = []
    all_err = {True: [], False: []}
    all_z = {True: [], False: []}
    all_tv = {True: [], False: []}
    flight_z: dict[str, list] = {"with the fit's cross-covariance": [], "bounces independent": []}
    time_pairs: tuple[list, list] = ([], [])
    truth_z: list[np.ndarray] = []
    resid: list[tuple[pd.DataFrame, dict, pd.DataFrame]] = []
    rng = np.random.default_rng(0)
    for seed in seeds:
        d = ensure_seed(root, seed, light=args.light, crf=args.crf)
        for with_cam in (True, False):
            res = annotate_bounces(AnnotateConfig(
                video=d / "overhead.mp4", grid=d / "grid.json",
                camera=(d / "overhead_camera.yaml") if with_cam else None,
                readout_s=args.readout))
            truth = pd.read_csv(d / "truth_bounces.csv")
            e, z, tv, missed, spurious = match(res.bounces, truth)
            if with_cam and args.flights:
                for key, zz in flight_differences(res, truth).items():
                    flight_z[key].extend(zz)
                for acc, new in zip(time_pairs, throw_time_pairs(res, truth), strict=True):
                    acc.extend(new)
                truth_z.append(truth_z_scores(res, d))
            if with_cam and args.residuals:
                resid.append((*residuals(res, d, seed, truth, rng), truth))
            all_tv[with_cam].append(tv)
            all_err[with_cam].append(e)
            all_z[with_cam].append(z)
            row = {
                "seed": seed, "camera": with_cam, "bounces": len(res.bounces),
                "truth": len(truth), "missed": missed, "spurious": spurious,
                "floor_rms_mm": 1e3 * float(np.sqrt(np.mean(e[:, 1] ** 2 + e[:, 2] ** 2))),
                "time_rms_ms": 1e3 * float(np.sqrt(np.mean(e[:, 0] ** 2))),
                "within_2sigma": float(np.mean(np.abs(z) < 2)),
            }
            if with_cam and not args.no_timing:
                row |= speed(d, args.repeats, args.against, args.blas_threads)
            rows.append(row)
            print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in row.items()), flush=True)
    table = pd.DataFrame(rows)
    print()
    for with_cam in (True, False):
        e = np.concatenate(all_err[with_cam])
        z = np.abs(np.concatenate(all_z[with_cam]))
        sub = table[table.camera == with_cam]
        label = "with --camera" if with_cam else "without --camera (calibrated from the tags)"
        print(f"{label}: {len(seeds)} seeds, {int(sub.truth.sum())} true bounces, "
              f"missed {int(sub.missed.sum())}, spurious {int(sub.spurious.sum())}")
        print(f"  floor-point RMS {1e3 * np.sqrt(np.mean(e[:, 1]**2 + e[:, 2]**2)):.2f} mm "
              f"(max {1e3 * np.max(np.hypot(e[:, 1], e[:, 2])):.2f} mm), "
              f"time RMS {1e3 * np.sqrt(np.mean(e[:, 0]**2)):.2f} ms "
              f"(max {1e3 * np.max(np.abs(e[:, 0])):.2f} ms)")
        tv = np.concatenate(all_tv[with_cam])
        print(f"  time RMS from the video alone (before the audio refinement) "
              f"{1e3 * np.sqrt(np.mean(tv[:, 0]**2)):.2f} ms "
              f"(max {1e3 * np.max(np.abs(tv[:, 0])):.2f} ms), "
              f"within 2 sigma {np.mean(np.abs(tv[:, 1]) < 2):.1%}")
        print(f"  within 2 sigma: t {np.mean(z[:, 0] < 2):.1%}, x {np.mean(z[:, 1] < 2):.1%}, "
              f"y {np.mean(z[:, 2] < 2):.1%}, all {np.mean(z < 2):.1%}")
        print(f"  {rms_z(z, tv, len(seeds))}")
        print(f"  {delay_allowances(tv)}")
        print(f"  {session_offsets(all_err[with_cam], all_z[with_cam])}")
    if "ratio" in table:
        t = table.dropna(subset=["ratio"])
        print(f"speed: command {t.command_s.median():.2f} s vs decode only {t.decode_s.median():.2f} s "
              f"(medians); ratio median {t.ratio.median():.2f}, range {t.ratio.min():.2f}-"
              f"{t.ratio.max():.2f}")
        print(f"speed, CPU time (user + system): command {t.command_cpu_s.median():.2f} s vs "
              f"decode only {t.decode_cpu_s.median():.2f} s (medians); ratio median "
              f"{t.cpu_ratio.median():.2f}, range {t.cpu_ratio.min():.2f}-{t.cpu_ratio.max():.2f}"
              f"; load average {os.getloadavg()[0]:.1f}")
        if "against_ratio" in t:
            print(f"speed of {args.against} in the same rotation: ratio median "
                  f"{t.against_ratio.median():.2f}, CPU {t.against_cpu_ratio.median():.2f}")
        if "blas_ratio" in t:
            print(f"speed with BLAS on {args.blas_threads} threads in the same rotation: ratio "
                  f"median {t.blas_ratio.median():.2f}, CPU {t.blas_cpu_ratio.median():.2f}")
    if args.flights:
        for key, zz in flight_z.items():
            a = np.abs(np.array(zz))
            print(f"consecutive-bounce differences, {key}: {len(a)} pairs, within 2 sigma "
                  f"(dt, dx, dy) {np.mean(a < 2, axis=0).round(3).tolist()}, rms z "
                  f"{np.sqrt(np.mean(a**2, axis=0)).round(2).tolist()}")
    if args.flights and time_pairs[0]:
        print(f"video-only bounce times within a throw: mean product of the errors of "
              f"{len(time_pairs[0])} pairs over their mean square "
              f"{np.mean(time_pairs[0]) / np.mean(time_pairs[1]):+.2f}")
    if args.flights and truth_z:
        a = np.abs(np.concatenate(truth_z))
        print(f"estimate truth from the annotated bounces vs the true trajectory: {len(a)} "
              f"samples, within 2 sigma (x, y, z, vx, vy, vz) "
              f"{np.mean(a < 2, axis=0).round(3).tolist()}, rms z "
              f"{np.sqrt(np.mean(a**2, axis=0)).round(2).tolist()}")
    if args.residuals:
        print("detections against the exact truth (with --camera):")
        print(residual_summary(resid, lit_table_path(args.lit_table, "hd", args)))
    if args.long and not args.no_timing:
        d = ensure_seed(root, 21, throws=20, light=args.light, crf=args.crf)
        res = annotate_bounces(AnnotateConfig(video=d / "overhead.mp4", grid=d / "grid.json",
                                              camera=d / "overhead_camera.yaml"))
        truth = pd.read_csv(d / "truth_bounces.csv")
        e, _, _, missed, spurious = match(res.bounces, truth)
        sp = speed(d, args.repeats)
        dur = float(res.summary["timing"]["duration_s"])
        print(f"long session (seed 21, 20 throws, {dur:.0f} s, {len(truth)} bounces; missed "
              f"{missed}, spurious {spurious}, floor RMS "
              f"{1e3 * np.sqrt(np.mean(e[:, 1]**2 + e[:, 2]**2)):.2f} mm): command "
              f"{sp['command_s']:.2f} s vs decode only {sp['decode_s']:.2f} s, ratio "
              f"{sp['ratio']:.2f} (CPU time {sp['command_cpu_s']:.2f} s vs "
              f"{sp['decode_cpu_s']:.2f} s, ratio {sp['cpu_ratio']:.2f})")
    if args.breakdown and not args.no_timing:
        d = ensure_seed(root, seeds[0], light=args.light, crf=args.crf)
        print("where the time goes (seed", seeds[0], "):", breakdown(d))


if __name__ == "__main__":
    main()

"""``annotate bounces`` on footage from the cameras labs have: rolling shutter, flicker, steps.

For each preset and seed, ``simulate experiment --preset P --seed S --throws N`` (N in
``THROWS``) is generated
once into ``--dir`` (default under /tmp, never the repository; the webcam, which annotate does
not read, is rendered cheaply) and annotated through the command, as a user runs it:

- ``known``: with ``--camera`` (the simulator's camera file states the true readout);
- ``unknown``: with ``--camera`` but the ``rolling_shutter_readout_s`` key removed (what a
  lab's own calibration file looks like), so annotate must do without or estimate it.

Printed per preset and mode: bounces found, missed and spurious; bounce-time RMS (the final
time, and the video-only time before the audio refinement) absolute and row-dependent (after
removing each session's constant offset); the slope of the time error against the bounce's
image row (ms per image height: minus the readout a method leaves uncorrected); floor-point
RMS; the fraction of errors within 2 sigma for t, x, y and the RMS of their z-scores; the
delay the video-only times show and each session's median time error (what the estimated audio
offset carries into the session's refined times: ``bench_annotate.session_offsets``); the
readout annotate reports (with its sigma and source) against the truth; the speed of the
command against a pure decode of the same file on the first seed (``bench_annotate.speed``);
with ``--residuals`` the detections against the simulator's exact image of the ball, the bias
sizes ``FitConfig`` allows for (``detection_truth``, as ``bench_annotate.py --residuals``
prints them for hd), and with ``--lit-table DIR`` each preset's per-throw pulls along the lit
side in ``DIR/<preset>[-light-X-Y-Z][-crfN].csv`` (``python benchmarks/detection_truth.py
DIR/*.csv`` pools them).

Presets: ``phone`` and ``actioncam`` (docs/simulate.md), and two cases beside them:
``hdflicker``, the hd preset (global shutter) under 100 Hz light of 10 % depth with three
auto-exposure steps; ``actioncam5994``, the action camera at 59.94 fps (NTSC-rate video, as
most cameras sold for 60 Hz grids record) with exact frame times (no jitter), whose 120 Hz bands
drift by 0.12 Hz instead of standing still; ``phoneglobal`` and ``actioncamglobal``, the same
scenes, lenses, noise, flicker and exposure steps with a global shutter (readout 0), the like-
for-like counterpart of each rolling-shutter preset ("floor points no worse than global
shutter"). ``--light X,Y,Z`` turns the scene's light and ``--crf N`` sets the overhead
camera's compression for every preset (``clirun.variant_toml``; footage in a ``--dir`` of its
own), as ``bench_annotate.py`` does for hd.

Usage::

    nice -n 10 .venv/bin/python benchmarks/bench_rolling_shutter.py --seeds 1-10 \\
        --presets phone,actioncam,hdflicker [--dir /tmp/hitme-bench-rs] [--modes known,unknown] \\
        [--residuals [--lit-table DIR]] [--light 0.4,0.3,1] [--crf 30]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from bench_annotate import (
    delay_allowances,
    match,
    residual_report,
    rms_z,
    session_offsets,
    speed,
)
from clirun import (
    CHEAP_WEBCAM,
    add_lit_table_option,
    add_variant_options,
    ensure_experiment,
    lit_table_path,
    parse_seeds,
    variant_toml,
)

from hitme.camerafile import load_camera, save_camera

BIN = Path(sys.executable).parent
HD_FLICKER = """
[overhead]
flicker_hz = 100.0
flicker_depth = 0.1
ae_steps = 3
"""
NTSC = """
[overhead]
fps = 59.94
jitter_s = 0.0
"""
GLOBAL = """
[overhead]
readout_s = 0.0
"""
EXTRA = {"hdflicker": ("hd", HD_FLICKER), "actioncam5994": ("actioncam", NTSC),
         "phoneglobal": ("phone", GLOBAL), "actioncamglobal": ("actioncam", GLOBAL)}
"""Cases beside the presets: the preset they change and the change."""


THROWS = {"phone": 3, "actioncam": 2, "hdflicker": 3, "actioncam5994": 2, "phoneglobal": 3,
          "actioncamglobal": 2}
"""Throws per seed (3 bounces each): the 60 fps actioncam renders twice the frames."""


def ensure_footage(root: Path, name: str, seed: int, light=None, crf: int | None = None) -> Path:
    """The experiment folder of one preset (or :data:`EXTRA` case) and seed, with the light
    turned toward ``light`` and the overhead CRF ``crf`` when given (clirun.variant_toml)."""
    preset, change = EXTRA.get(name, (name, ""))
    return ensure_experiment(root / f"{name}{seed}", preset, seed, THROWS[name],
                             variant_toml(CHEAP_WEBCAM + change, light, crf))

def camera_without_readout(d: Path) -> Path:
    """A copy of the experiment's camera file without the readout key (a lab's own file)."""
    out = d / "overhead_camera_noreadout.yaml"
    if not out.exists():
        cam = load_camera(d / "overhead_camera.yaml")
        save_camera(out, dataclasses.replace(cam, rolling_shutter_readout_s=None))
    return out


def annotate(d: Path, mode: str, out_csv: Path) -> dict:
    """Run ``annotate bounces`` on one experiment; its ``--json`` summary."""
    cam = d / "overhead_camera.yaml" if mode == "known" else camera_without_readout(d)
    cmd = [str(BIN / "annotate"), "bounces", str(d / "overhead.mp4"), "--grid",
           str(d / "grid.json"), "--camera", str(cam), "-o", str(out_csv), "--force", "--json"]
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(done.stdout)


def bounce_rows(d: Path, truth: pd.DataFrame) -> np.ndarray:
    """The image row fraction v / H of each true bounce's ball centre."""
    cam = load_camera(d / "overhead_camera.yaml")
    r = json.loads((d / "scene.json").read_text())["ball_diameter_m"] / 2
    pts = np.column_stack([truth.x_m, truth.y_m, np.full(len(truth), r)])
    return cam.project(pts)[:, 1] / cam.height


def matched_rows(bounces: pd.DataFrame, truth: pd.DataFrame, rows: np.ndarray,
                 tol_s: float = 0.05) -> np.ndarray:
    """The row fraction of the true bounce each annotated one is matched with (as ``match``)."""
    used: set[int] = set()
    out = []
    tt = truth["t_s"].to_numpy()
    for t in bounces["t_s"]:
        j = int(np.argmin(np.abs(tt - t)))
        if abs(tt[j] - t) > tol_s or j in used:
            continue
        used.add(j)
        out.append(rows[j])
    return np.array(out)


def readout_of(summary: dict, footage: bool = False) -> tuple[float, float, str]:
    """``(readout_s, sigma_s, source)`` from a ``--json`` summary (NaN where not reported):
    the readout used, or with ``footage`` the footage's own estimate."""
    r = summary.get("readout") or {}
    if footage:
        r = r.get("footage") or {}
    return (float(r.get("readout_s", np.nan)), float(r.get("sigma_s", np.nan)),
            str(r.get("source", "not reported")))


def session(d: Path, mode: str) -> dict:
    """Errors of one annotated experiment against its truth."""
    truth = pd.read_csv(d / "truth_bounces.csv")
    with tempfile.TemporaryDirectory() as tmp:
        summary = annotate(d, mode, Path(tmp) / "b.csv")
        bounces = pd.read_csv(Path(tmp) / "b.csv")
    e, z, tv, missed, spurious = match(bounces, truth)
    rows = matched_rows(bounces, truth, bounce_rows(d, truth))
    true_readout = load_camera(d / "overhead_camera.yaml").rolling_shutter_readout_s or 0.0
    return {"e": e, "z": z, "tv": tv, "rows": rows, "missed": missed, "spurious": spurious,
            "n_truth": len(truth), "readout": readout_of(summary), "true_readout": true_readout,
            "footage_readout": readout_of(summary, footage=True),
            "budget": summary.get("budget", []), "flicker": summary.get("flicker", {}),
            "true_steps": true_steps(d)}


def true_steps(d: Path) -> int:
    """How many auto-exposure steps the simulator made."""
    cams = json.loads((d / "scene.json").read_text())["cameras"]["overhead"]
    return len(cams.get("exposure_steps", []))


def budget_table(sessions: list[dict]) -> str:
    """RMS over the bounces of each source's sigma of t (ms), x and y (mm): the GUM table."""
    parts: dict[str, list] = {}
    for s in sessions:
        for b in s["budget"]:
            for name, c in b["sources"].items():
                parts.setdefault(name, []).append([c["sigma_t_s"], c["sigma_x_m"], c["sigma_y_m"]])
    lines = ["  | source | sigma_t (ms) | sigma_x (mm) | sigma_y (mm) |", "  |---|---|---|---|"]
    for name, vals in parts.items():
        v = np.sqrt(np.mean(np.square(vals), axis=0)) * 1e3
        lines.append(f"  | {name} | {v[0]:.2f} | {v[1]:.2f} | {v[2]:.2f} |")
    return "\n".join(lines)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if len(a) else float("nan")


def report(name: str, mode: str, sessions: list[dict]) -> None:
    """Print one preset and mode's figures over its sessions."""
    e = np.concatenate([s["e"] for s in sessions])
    z = np.abs(np.concatenate([s["z"] for s in sessions]))
    tv = np.concatenate([s["tv"] for s in sessions])
    rows = np.concatenate([s["rows"] for s in sessions])
    # Row-dependent part: each session's constant offset removed.
    centred = np.concatenate([s["e"][:, 0] - s["e"][:, 0].mean() for s in sessions])
    centred_v = np.concatenate([s["tv"][:, 0] - s["tv"][:, 0].mean() for s in sessions])
    slope = np.polyfit(rows, e[:, 0], 1)[0] if len(rows) > 2 else float("nan")
    missed = sum(s["missed"] for s in sessions)
    spurious = sum(s["spurious"] for s in sessions)
    n_truth = sum(s["n_truth"] for s in sessions)
    print(f"{name} / readout {mode}: {len(sessions)} seeds, {n_truth} true bounces, missed "
          f"{missed}, spurious {spurious}")
    print(f"  time RMS {1e3 * _rms(e[:, 0]):.2f} ms (video only {1e3 * _rms(tv[:, 0]):.2f} ms); "
          f"row-dependent (session offset removed) {1e3 * _rms(centred):.2f} ms (video only "
          f"{1e3 * _rms(centred_v):.2f} ms); slope vs row {1e3 * slope:+.2f} ms per image height")
    print(f"  floor-point RMS {1e3 * _rms(np.hypot(e[:, 1], e[:, 2])):.2f} mm; within 2 sigma: "
          f"t {np.mean(z[:, 0] < 2):.1%} (video only {np.mean(np.abs(tv[:, 1]) < 2):.1%}), "
          f"x {np.mean(z[:, 1] < 2):.1%}, y {np.mean(z[:, 2] < 2):.1%}")
    print(f"  {rms_z(z, tv, len(sessions))}")
    print(f"  {delay_allowances(tv)}")
    print(f"  {session_offsets([s['e'] for s in sessions], [s['z'] for s in sessions])}")
    rec = np.array([s["readout"][:2] for s in sessions])
    true = np.array([s["true_readout"] for s in sessions])
    sources = sorted({s["readout"][2] for s in sessions})
    if np.all(rec[:, 1] == 0):
        own = np.array([s["footage_readout"][:2] for s in sessions])
        err = own[:, 0] - true
        print(f"  readout stated: {1e3 * np.mean(rec[:, 0]):.2f} ms ({', '.join(sources)}); the "
              f"footage's own estimate: RMS error {1e3 * _rms(err):.2f} ms, within 2 sigma "
              f"{np.mean(np.abs(err) < 2 * own[:, 1]):.0%}, sources "
              f"{', '.join(sorted({s['footage_readout'][2] for s in sessions}))}")
    elif np.isfinite(rec[:, 0]).any():
        err = rec[:, 0] - true
        rel = np.abs(err) / np.where(true > 0, true, np.nan)
        print(f"  readout reported {1e3 * np.nanmean(rec[:, 0]):.2f} ms (true "
              f"{1e3 * true.mean():.2f} ms): RMS error {1e3 * _rms(err[np.isfinite(err)]):.2f} ms, "
              f"within 10 % {np.nanmean(rel < 0.1):.0%}, within 2 sigma "
              f"{np.nanmean(np.abs(err) < 2 * rec[:, 1]):.0%}; source {', '.join(sources)}")
    else:
        print(f"  readout: not reported (true {1e3 * true.mean():.2f} ms)")
    fl = [s["flicker"] for s in sessions]
    if any(fl):
        freq = sorted({str(f.get("frequency_hz")) for f in fl})
        depth = np.mean([f.get("depth", 0.0) for f in fl])
        found = sum(len(f.get("exposure_steps", [])) for f in fl)
        print(f"  flicker detected: {', '.join(freq)} Hz, mean recorded depth {100 * depth:.1f} %; "
              f"exposure steps reported {found} (simulated {sum(s['true_steps'] for s in sessions)})")
    print("  uncertainty budget (RMS over the bounces):")
    print(budget_table(sessions))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--presets", default="phone,actioncam,hdflicker")
    ap.add_argument("--modes", default="known,unknown")
    ap.add_argument("--dir", default=str(Path(tempfile.gettempdir()) / "hitme-bench-rs"))
    ap.add_argument("--generate-only", action="store_true", help="make the footage and stop")
    ap.add_argument("--no-timing", action="store_true", help="accuracy only")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--residuals", action="store_true",
                    help="the detections against the exact truth, per preset (detection_truth)")
    add_variant_options(ap)
    add_lit_table_option(ap)
    args = ap.parse_args()
    root = Path(args.dir)
    seeds = parse_seeds(args.seeds)
    for name in args.presets.split(","):
        dirs = [ensure_footage(root, name, seed, args.light, args.crf) for seed in seeds]
        if args.generate_only:
            continue
        for mode in args.modes.split(","):
            report(name, mode, [session(d, mode) for d in dirs])
        if args.residuals:
            print(f"{name}: detections against the exact truth (readout known):")
            print(residual_report(zip(seeds, dirs, strict=True), EXTRA.get(name, (name, ""))[0],
                                  THROWS[name],
                                  lit_table=lit_table_path(args.lit_table, name, args)), flush=True)
        if not args.no_timing:
            sp = speed(dirs[0], args.repeats)
            print(f"  speed ({name} seed {seeds[0]}): command {sp['command_s']:.2f} s vs decode "
                  f"only {sp['decode_s']:.2f} s, ratio {sp['ratio']:.2f}", flush=True)


if __name__ == "__main__":
    main()

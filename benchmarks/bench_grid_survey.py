"""``grid survey`` on simulated footage of a grid laid by hand (issue 15).

For each seed, two experiments of one preset (default ``small``) are simulated into ``--dir``
(never the repository) and reused: the grid laid by hand (``--hand-laid``: 0.914 m roll
strips each 2 mm off, turned 0.03 degrees, stretched 0.1-0.3 %) and the same scene laid
perfectly (the same throws, noise and frames). Then:

- ``grid survey`` of the laid footage with the exact camera file, without a tape and with one
  simulated tape measure between the two tags farthest apart (the true distance plus 0.5 mm
  of noise); the surveyed tag centres against where the tags really lie
  (``grid_laid.json``), RMS after the gauge (similarity without a tape, rigid with one), and
  against the nominal grid.json for comparison;
- ``annotate bounces --camera`` of the laid footage with the nominal grid.json (today), with
  the surveyed grid (with the tape), with the true ``grid_laid.json`` (the best a survey can do), and of the
  perfectly laid footage with grid.json: floor-point RMS error
  against ``truth_bounces.csv``. The surveyed grid's floor frame is the laid grid's own, tied
  to grid.json by the least-squares gauge and scaled by the tape; its bounces are compared
  after the rigid motion that puts the surveyed tag centres on the true ones (the frame's
  definition), the others as they are.

Two comparisons, and they answer different questions. The *paired* one is on the same
footage: the surveyed grid against the true ``grid_laid.json`` (a grid.json exactly where
the tags lie, i.e. a perfectly laid grid from the pipeline's point of view), bounce by bounce
(matched by time): the difference of the floor RMS over the bounces both runs found, the RMS
of the per-bounce position differences, and the bounces only one run found. The *unpaired*
one is against the separately rendered perfectly laid scene: its per-seed figures differ by
the render noise of two footages (different pixels, different ball fits), not by the grid.

Prints one row per seed and the pooled figures side by side.

Usage::

    .venv/bin/python benchmarks/bench_grid_survey.py --seeds 1-10 [--preset small]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from clirun import parse_seeds, run_tool

from hitme.gridfile import load_grid


def _simulate(folder: Path, preset: str, seed: int, laid: bool, throws: int) -> Path:
    if not (folder / "scene.json").exists():
        run_tool("simulate.cli", ["experiment", "-o", folder, "--preset", preset, "--seed", seed,
                              "--throws", throws, *(["--hand-laid"] if laid else [])])
    return folder


def _transform(src: np.ndarray, dst: np.ndarray, similarity: bool):
    """The similarity (or rigid motion) mapping ``src`` onto ``dst`` by least squares."""
    ca, cb = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ca, dst - cb
    u, s, vt = np.linalg.svd(a.T @ b)
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    rot = (u @ d @ vt).T
    scale = float((s * np.diag(d)).sum() / (a**2).sum()) if similarity else 1.0
    return lambda p: scale * (np.asarray(p) - ca) @ rot.T + cb


def _centres(spec, ids):
    return np.array([spec.tag(int(i)).centre_m for i in ids])


def _floor_rms_mm(bounces: Path, truth: Path, gauge=None) -> float:
    b, t = pd.read_csv(bounces), pd.read_csv(truth)
    errs = []
    for _, row in b.iterrows():
        k = int(np.argmin(np.abs(t["t_s"] - row["t_s"])))
        if abs(t["t_s"][k] - row["t_s"]) > 0.05:
            continue
        xy = np.array([row["x_m"], row["y_m"]])
        if gauge is not None:
            xy = gauge(xy[None])[0]
        errs.append(xy - t[["x_m", "y_m"]].to_numpy()[k])
    return 1e3 * float(np.sqrt(np.mean(np.sum(np.square(errs), axis=1))))


def _matched(bounces: Path, other: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """Row pairs (indices into ``bounces``, into ``other``) of the same bounce (times within
    50 ms) and how many rows of either found no partner."""
    a, b = pd.read_csv(bounces), pd.read_csv(other)
    ia, ib = [], []
    for i, t in enumerate(a["t_s"]):
        k = int(np.argmin(np.abs(b["t_s"] - t))) if len(b) else -1
        if k >= 0 and abs(b["t_s"][k] - t) <= 0.05 and k not in ib:
            ia.append(i)
            ib.append(k)
    return np.array(ia, int), np.array(ib, int), len(a) + len(b) - 2 * len(ia)


def _paired(run: Path, ref: Path, truth: Path, gauge) -> dict:
    """The surveyed run ``run`` (its floor frame mapped by ``gauge``) against the reference run
    ``ref`` on the same footage, over the bounces both found: the difference of their floor
    RMS against ``truth``, the RMS of their per-bounce position differences, the unpaired."""
    ia, ib, unpaired = _matched(run, ref)  # both in the laid grid's frame after ``gauge``
    a, b = pd.read_csv(run).iloc[ia], pd.read_csv(ref).iloc[ib]
    t = pd.read_csv(truth)
    xa = gauge(a[["x_m", "y_m"]].to_numpy())
    xb = b[["x_m", "y_m"]].to_numpy()
    k = [int(np.argmin(np.abs(t["t_s"] - s))) for s in b["t_s"]]
    xt = t[["x_m", "y_m"]].to_numpy()[k]

    def rms(d):
        return 1e3 * float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))
    return {"paired_bounces": len(ia), "unpaired_bounces": unpaired,
            "paired_floor_diff_mm": rms(xa - xt) - rms(xb - xt),
            "paired_per_bounce_mm": rms(xa - xb)}


def _annotate(video_dir: Path, grid: Path, out: Path) -> Path:
    run_tool("annotate.cli", ["bounces", video_dir / "overhead.mp4", "--grid", grid, "--camera",
                          video_dir / "overhead_camera.yaml", "-o", out, "--force",
                          "--audio", "off"])
    return out


def _survey(laid: Path, out: Path, tape: list[str]) -> dict:
    return json.loads(run_tool("grid.cli", ["survey", laid / "overhead.mp4", "--grid",
                                        laid / "grid.json", "--camera",
                                        laid / "overhead_camera.yaml", "-o", out, "--force",
                                        "--json", *tape]))


def one_seed(root: Path, preset: str, seed: int, throws: int, rng) -> dict:
    laid = _simulate(root / f"laid{seed}", preset, seed, True, throws)
    perfect = _simulate(root / f"perfect{seed}", preset, seed, False, throws)
    truth = load_grid(laid / "grid_laid.json")
    nominal = load_grid(laid / "grid.json")
    row = {"seed": seed}
    ids, true_c = truth.tag_corners_m()
    true_c = true_c.mean(axis=1)
    far = np.unravel_index(np.argmax(np.linalg.norm(true_c[:, None] - true_c[None], axis=2)),
                           (len(ids), len(ids)))
    dist = float(np.linalg.norm(true_c[far[0]] - true_c[far[1]]) + rng.normal(0, 0.0005))
    tape = ["--tape", f"{ids[far[0]]},{ids[far[1]]},{dist:.5f}"]
    for name, extra, similarity in (("survey", [], True), ("survey_tape", tape, False)):
        out = root / f"{name}{seed}.json"
        _survey(laid, out, extra)
        surveyed = load_grid(out)
        seen = [t.id for t in surveyed.tags if t.extra.get("surveyed")]
        est, tru = _centres(surveyed, seen), _centres(truth, seen)
        gauge = _transform(est, tru, similarity)
        row[f"{name}_tags_mm"] = 1e3 * float(np.sqrt(np.mean(np.sum((gauge(est) - tru) ** 2, 1))))
        if name == "survey":  # the stated sigmas against the errors (x and y of every tag)
            sig = np.array([t.extra["sigma_m"] for t in surveyed.tags if t.extra.get("surveyed")])
            z = (gauge(est) - tru) / sig
            row["survey_z2"], row["survey_within_2sigma"] = float(np.mean(z**2)), float(
                np.mean(np.abs(z) < 2))
        nom = _centres(nominal, seen)
        g0 = _transform(nom, tru, similarity)
        row[f"{name}_nominal_tags_mm"] = 1e3 * float(np.sqrt(np.mean(np.sum((g0(nom) - tru) ** 2,
                                                                          1))))
        if name == "survey_tape":  # annotate with the grid a lab would use: surveyed, taped
            b = _annotate(laid, out, root / f"b_{name}{seed}.csv")
            row[f"{name}_bounces_mm"] = _floor_rms_mm(b, laid / "truth_bounces.csv", gauge)
            survey_run, survey_gauge = b, gauge
    b = _annotate(laid, laid / "grid_laid.json", root / f"b_truegrid{seed}.csv")
    row["true_grid_bounces_mm"] = _floor_rms_mm(b, laid / "truth_bounces.csv")
    row.update(_paired(survey_run, b, laid / "truth_bounces.csv", survey_gauge))
    b = _annotate(laid, laid / "grid.json", root / f"b_nominal{seed}.csv")
    row["nominal_bounces_mm"] = _floor_rms_mm(b, laid / "truth_bounces.csv")
    b = _annotate(perfect, perfect / "grid.json", root / f"b_perfect{seed}.csv")
    row["perfect_bounces_mm"] = _floor_rms_mm(b, perfect / "truth_bounces.csv")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--preset", default="small")
    ap.add_argument("--throws", type=int, default=2)
    ap.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()) / "hitme-bench-survey")
    args = ap.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    rows = []
    for seed in parse_seeds(args.seeds):
        rows.append(one_seed(args.dir, args.preset, seed, args.throws, rng))
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v
                          for k, v in rows[-1].items()}), flush=True)
    df = pd.DataFrame(rows)

    def pooled(col):  # RMS over seeds of per-seed RMS figures
        return float(np.sqrt(np.mean(df[col] ** 2)))

    print(f"\n{len(df)} seeds, preset {args.preset}, {args.throws} throws each")
    print("tag centres, RMS after the gauge (mm):   surveyed / nominal grid.json")
    print(f"  no tape (similarity gauge)             {pooled('survey_tags_mm'):.3f} / "
          f"{pooled('survey_nominal_tags_mm'):.3f}")
    print(f"  one tape (rigid gauge)                 {pooled('survey_tape_tags_mm'):.3f} / "
          f"{pooled('survey_tape_nominal_tags_mm'):.3f}")
    print(f"  stated sigmas (no tape): {100 * df['survey_within_2sigma'].mean():.1f} % of the "
          f"tags' x, y errors within 2 sigma, RMS z {np.sqrt(df['survey_z2'].mean()):.2f}")
    print("annotate bounces --camera, floor RMS (mm):")
    print(f"  perfectly laid grid, grid.json         {pooled('perfect_bounces_mm'):.3f}")
    print(f"  laid by hand, nominal grid.json        {pooled('nominal_bounces_mm'):.3f}")
    print(f"  laid by hand, the true grid_laid.json  {pooled('true_grid_bounces_mm'):.3f}")
    print(f"  laid by hand, surveyed (one tape)      {pooled('survey_tape_bounces_mm'):.3f}")
    for ref in ("perfect", "true_grid"):
        diff = df["survey_tape_bounces_mm"] - df[f"{ref}_bounces_mm"]
        print(f"  surveyed (tape) minus {ref.replace('_', ' ')}, per seed: median "
              f"{diff.median():+.3f}, RMS {np.sqrt(np.mean(diff**2)):.3f}, max "
              f"|{diff.abs().max():.3f}|")
    d, p = df["paired_floor_diff_mm"], df["paired_per_bounce_mm"]
    print("paired, same footage: surveyed grid vs the true grid_laid.json, bounces both found "
          f"({df['paired_bounces'].sum()}; {df['unpaired_bounces'].sum()} found by one run only)")
    print(f"  floor RMS difference per seed: median {d.median():+.3f}, RMS "
          f"{np.sqrt(np.mean(d**2)):.3f}, max |{d.abs().max():.3f}| mm")
    n = df["paired_bounces"]
    pooled_p = np.sqrt(np.sum(p**2 * n) / n.sum())
    print(f"  per-bounce position difference, RMS per seed: median {p.median():.3f}, "
          f"max {p.max():.3f} mm; pooled {pooled_p:.3f} mm")


if __name__ == "__main__":
    main()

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

from pathlib import Path

import numpy as np
import pandas as pd
from clirun import scene_config

from annotate import selection
from annotate.allowances import lit_pull
from annotate.errors import BallNotFoundError
from annotate.fit import LOCAL_BIAS_HEIGHT_M, height_pattern
from annotate.fitconfig import FitConfig
from annotate.throws import Track

LOW_M = 0.3
"""Centre heights below this are "near the floor" in the per-frame table."""


def exact_observations(d: Path, seed: int, res, preset_name: str = "hd", throws: int | None = None
                       ) -> list[tuple[Track, Track, np.ndarray, np.ndarray]]:
    """Per fitted throw: (detections, exact observations, true centre heights, the light's
    angle from the camera's view of the ball, degrees: what the pull toward the lit side
    grows with, ``tests/test_annotate_ballfit.py``).

    The exact observation of a frame is the mean image of the true sphere over its exposure
    instants (the frame's own exposure, ``frames_overhead.csv``) around its centre row's
    time (``hitme.camera.row_time_s``: row 0 at the frame's time, a rolling shutter's rows
    later; the row is the exact centre's, found by iterating twice)."""
    from hitme.camera import row_time_s
    from simulate.experiment import plan_scene
    from simulate.frame import exposure_offsets

    cfg = scene_config(d, preset_name, seed, throws)
    scene = plan_scene(cfg)
    cam, t_true = scene.cameras["overhead"], scene.frames["overhead"].t_true_s
    frames = pd.read_csv(d / "frames_overhead.csv")
    # Older footage has no per-frame exposure column: the configured one throughout.
    exposure = (frames.set_index("frame").exposure_s if "exposure_s" in frames
                else pd.Series(cfg.overhead.exposure_s, index=frames.frame))
    readout, height = cfg.overhead.readout_s, cfg.overhead.height
    radius = cfg.ball.diameter_m / 2
    centre = cam.centre_g()
    light = np.asarray(cfg.light_direction, np.float64) / np.linalg.norm(cfg.light_direction)
    out = []
    for tr, _ in res.fits:
        offsets = np.array([exposure_offsets(cfg.overhead, float(exposure.loc[f]))
                            for f in tr.frame])
        rows = tr.uv_px[:, 1]
        for _ in range(3 if readout > 0 else 1):
            t = row_time_s(t_true[tr.frame], rows, readout, height)[:, None] + offsets
            p, _, which = scene.motion.state(t.ravel())
            uv, r = cam.sphere_image(p, radius)
            S = offsets.shape[1]
            rows = uv.reshape(-1, S, 2).mean(1)[:, 1]
        ok = (which.reshape(-1, S) > 0).all(axis=1)
        exact = Track(tr.t_s, uv.reshape(-1, S, 2).mean(1), r.reshape(-1, S).mean(1), tr.frame)
        mid = p.reshape(-1, S, 3).mean(1)
        view = centre - mid
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        angle = np.degrees(np.arccos(np.clip(view @ light, -1.0, 1.0)))
        out.append((tr.subset(ok), exact.subset(ok), mid[ok, 2], angle[ok]))
    return out


def frame_residuals(throws, res) -> pd.DataFrame:
    """One row per kept (inlier) frame: du, dv (px), radius ratio, true height ``z`` and
    ``above``, its height above the contact height (``z - D/2``), time, throw,
    the error along the exact image's motion (px), that motion's speed (px/s), the
    throw's lit direction (``lit_u``, ``lit_v``: :meth:`annotate.throws.Track.lit_direction`,
    NaN without one), the throw's image motion from its first frame to its last (``move_u``,
    ``move_v``: :meth:`annotate.throws.Track.motion_direction`, NaN without one), the
    throw's saturated share (``saturated``: :meth:`annotate.throws.Track.saturated_share`,
    NaN without one), the light's angle from the camera's view (``light_view_deg``) and the
    ball's exact radius (``r_px``)."""
    rows = []
    radius = res.summary["diameter_m"] / 2
    for i, ((tr, exact, z, angle), (full, fit)) in enumerate(zip(throws, res.fits, strict=True)):
        keep = np.isin(tr.frame, full.frame[fit.inliers])
        lit = tr.lit_direction()
        lit = np.full(2, np.nan) if lit is None else lit
        e = tr.uv_px - exact.uv_px
        # The exact image's motion: the error along it over its speed is a delay.
        vel = np.gradient(exact.uv_px, exact.t_s, axis=0)
        speed = np.linalg.norm(vel, axis=1)
        along = np.sum(e * vel, axis=1) / np.maximum(speed, 1e-9)
        move = tr.motion_direction()
        move = np.full(2, np.nan) if move is None else move
        share = tr.saturated_share()
        rows.append(pd.DataFrame({"du": e[keep, 0], "dv": e[keep, 1],
                                  "ratio": (tr.r_px / exact.r_px)[keep], "z": z[keep],
                                  "above": z[keep] - radius, "t": tr.t_s[keep], "throw": i,
                                  "along": along[keep], "speed": speed[keep],
                                  "lit_u": lit[0], "lit_v": lit[1],
                                  "move_u": move[0], "move_v": move[1],
                                  "saturated": np.nan if share is None else share,
                                  "light_view_deg": angle[keep], "r_px": exact.r_px[keep]}))
    return pd.concat(rows, ignore_index=True)



COLUMNS = ("du", "dv", "ratio")
"""The detection errors: centre u, v (px) and radius ratio - 1 (the fit's patterns)."""


def _excess(coefs: list, variances: list) -> np.ndarray:
    """Rms of per-group bias estimates less their own noise: sqrt(mean c^2 - mean var)."""
    c, v = np.asarray(coefs), np.asarray(variances)
    return np.sqrt(np.maximum(np.mean(c**2, axis=0) - np.mean(v, axis=0), 0.0))


def _throw_fit(g: pd.DataFrame):
    """One throw's errors against ``annotate.fit.bias_patterns``' throw-wide shapes: the
    coefficients (2, 3) of a constant and of the height pattern (0 at the lowest frame, rms
    1), their white-noise variances (2, 3) and the frames' residuals about the fit (n, 3)."""
    z = g.z.to_numpy()
    X = np.column_stack([np.ones(len(z)), height_pattern(z)])
    Y = g[list(COLUMNS)].to_numpy() - np.array([0.0, 0.0, 1.0])
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    resid = Y - X @ coef
    s2 = np.sum(resid**2, axis=0) / max(len(z) - 2, 1)
    var = np.outer(np.diag(np.linalg.inv(X.T @ X)), s2)
    return coef, var, resid


def contact_bias(seeds: list[tuple[pd.DataFrame, pd.DataFrame]]) -> dict[str, np.ndarray]:
    """The detection-bias sizes ``FitConfig`` allows for, measured over ``(frames, truth
    bounces)`` of several seeds, each (3,) for u, v (px) and the radius ratio (GUM type B
    allowances for the fit's patterns, ``annotate.fit.bias_patterns``):

    - ``constant``, ``height``: per throw, the least-squares coefficients of a constant and
      of the height pattern in its frames' errors; their rms over the throws less their own
      (white) noise (``detector_bias_px``; ``radius_bias`` for the radius's height pattern:
      a constant ratio is the fit's rho);
    - ``contact``: per true bounce, the mean of its frames whose centre is less than
      ``annotate.fit.LOCAL_BIAS_HEIGHT_M`` above its contact height (the fit's window; nearest
      that bounce in time) about its throw's constant + height fit; rms less the low frames'
      scatter over the square root of their number (``local_bias_px``,
      ``local_radius_bias``);
    - ``contact_raw``: the same means without the throw's fit removed (how it was measured
      before);
    - the throw-wide constant along and across the lit side: :func:`lit_model`;
    - ``lag`` (3,): the detections' delay, s: per throw, the least-squares ``lag`` of
      ``along = -lag * speed`` (the error along the exact image's motion, a detection that
      trails the ball); its mean and sd over the throws and its rms less its own noise
      (the delay is real, but it does not reach the bounce times throw by throw:
      ``detection_lag_s`` and ``common_lag_s`` are sized from the video-only times'
      errors instead, ``bench_annotate.delay_allowances``).
    """
    coefs, cvars, means, mvars, raw, lags, lvars = [], [], [], [], [], [], []
    for frames, truth in seeds:
        tb = truth.t_s.to_numpy()
        for _, g in frames.groupby("throw"):
            if len(g) < 6:
                continue
            # The delay: along = -lag * speed, by least squares over the throw's frames.
            sp, al = g.speed.to_numpy(), g.along.to_numpy()
            lags.append(-float(al @ sp) / float(sp @ sp))
            lvars.append(float(np.var(al + lags[-1] * sp)) / float(sp @ sp))
            coef, var, resid = _throw_fit(g)
            coefs.append(coef)
            cvars.append(var)
            low = (g.above < LOCAL_BIAS_HEIGHT_M).to_numpy()
            k = np.argmin(np.abs(g.t.to_numpy()[:, None] - tb[None, :]), axis=1)
            err = g[list(COLUMNS)].to_numpy() - np.array([0.0, 0.0, 1.0])
            sd2 = np.var(resid[low], axis=0, ddof=1) if low.sum() > 2 else np.zeros(3)
            for j in np.unique(k[low]):
                m = low & (k == j)
                if m.sum() >= 2:
                    means.append(resid[m].mean(axis=0))
                    raw.append(err[m].mean(axis=0))
                    mvars.append(sd2 / m.sum())  # the raw means' noise too
    coefs, cvars = np.asarray(coefs), np.asarray(cvars)
    return {"constant": _excess(list(coefs[:, 0]), list(cvars[:, 0])),
            "height": _excess(list(coefs[:, 1]), list(cvars[:, 1])),
            "contact": _excess(means, mvars), "contact_raw": _excess(raw, mvars),
            "lag": np.array([np.mean(lags), np.std(lags), float(_excess(lags, lvars))]),
            "throws": np.array([len(coefs)]), "contacts": np.array([len(means)])}


def _lit_sizes(throws: pd.DataFrame) -> np.ndarray:
    """The rms less noise (2,) of :func:`lit_throws`' constants along and across the lit side."""
    return _excess(list(throws[["along", "across"]].to_numpy()),
                   list(throws[["var_along", "var_across"]].to_numpy()))


def lit_throws(frames_per_seed: list[pd.DataFrame]) -> pd.DataFrame:
    """One row per throw with a lit direction: its constant's centre coefficient along the
    lit direction and across it (``along``, ``across``, px, with their white-noise variances
    ``var_along``, ``var_across``; :func:`contact_bias`), the cosine and sine of the angle
    from the lit direction to the throw's image motion (``cos``, ``sin``) and its mean
    saturated share (``saturated``): what :func:`lit_model` fits. A throw without a motion
    direction has cos 0 and sin 0, as :func:`annotate.allowances.lit_allowance` takes it."""
    rows = []
    for frames in frames_per_seed:
        for _, g in frames.groupby("throw"):
            L = g[["lit_u", "lit_v"]].to_numpy()[0]
            if len(g) < 6 or not np.isfinite(L).all():
                continue
            coef, var, _ = _throw_fit(g)
            rot = np.array([L, [-L[1], L[0]]])  # along, across
            m = np.nan_to_num(g[["move_u", "move_v"]].to_numpy()[0])
            (al, ac), (val, vac) = rot @ coef[0, :2], rot**2 @ var[0, :2]
            rows.append({"along": al, "across": ac, "var_along": val, "var_across": vac,
                         "cos": float(L @ m), "sin": float(L[0] * m[1] - L[1] * m[0]),
                         "saturated": float(g.saturated.iloc[0])})
    return pd.DataFrame(rows, columns=["along", "across", "var_along", "var_across", "cos",
                                       "sin", "saturated"])


def lit_model(throws: pd.DataFrame, cfg: FitConfig | None = None) -> dict[str, float]:
    """The throw-wide pull along the lit side against :func:`annotate.allowances.lit_allowance`'s
    model ``along = L - g cos + k saturated`` over the throws of :func:`lit_throws`:

    - ``L``, ``g``, ``k`` and their standard errors ``se_L``, ``se_g``, ``se_k``: the model's
      least-squares coefficients over these throws (well determined only over scenes whose
      lights and motions differ: pool several runs' tables, ``main``); ``g_across``: the
      trailing's coefficient across the lit side (``across = c - g sin``), the same
      mechanism seen from the side;
    - ``scatter``: the rms about the *configured* model (``cfg``'s ``lit_bias_px``,
      ``trail_bias_px``, ``saturation_bias_px``) less the throws' own noise, what
      ``lit_scatter_px`` must cover; ``mean``, ``mean_cos``, ``mean_saturated``;
    - ``rms_along``, ``rms_across``: the constant's rms less noise along and across the lit
      side, whatever its cause (``across_lit_bias_px``; along it, what the single allowance
      was sized from before the model).

    Empty with fewer than 4 throws.
    """
    cfg = cfg or FitConfig()
    t = throws.dropna()
    if len(t) < 4:
        return {}
    X = np.column_stack([np.ones(len(t)), -t.cos, t.saturated])
    coef, *_ = np.linalg.lstsq(X, t.along, rcond=None)
    resid = t.along - X @ coef
    cov = np.linalg.pinv(X.T @ X) * float(resid @ resid) / max(len(t) - 3, 1)
    Xa = np.column_stack([np.ones(len(t)), -t.sin])
    g_across = float(np.linalg.lstsq(Xa, t.across, rcond=None)[0][1])
    model = lit_pull(cfg, t.cos, t.saturated)
    scatter = float(_excess(list(t.along - model), list(t.var_along)))
    se = np.sqrt(np.diag(cov))
    rms_along, rms_across = _lit_sizes(t)
    return {"rms_along": float(rms_along), "rms_across": float(rms_across),
            "L": coef[0], "g": coef[1], "k": coef[2], "se_L": se[0], "se_g": se[1],
            "se_k": se[2], "g_across": g_across, "scatter": scatter, "throws": len(t),
            "mean": float(t.along.mean()), "mean_cos": float(t.cos.mean()),
            "mean_saturated": float(t.saturated.mean())}


def lit_lines(model: dict[str, float]) -> list[str]:
    """:func:`lit_model`'s printed lines."""
    if not model:
        return []
    m = model
    return [f"    pull along the lit side per throw ({m['throws']} throws): mean {m['mean']:+.3f} px "
            f"at cos(lit, motion) {m['mean_cos']:+.2f} and saturated share "
            f"{m['mean_saturated']:.3f}; about FitConfig's L - g cos + k share, rms less noise "
            f"{m['scatter']:.3f} px (lit_scatter_px)",
            f"    fitted over these throws: L {m['L']:+.3f} ({m['se_L']:.3f}), g {m['g']:+.3f} "
            f"({m['se_g']:.3f}), k {m['k']:+.3f} ({m['se_k']:.3f}) px; g across the lit side "
            f"{m['g_across']:+.3f} px"]


def bounce_errors(throws, res, truth: pd.DataFrame, sd_px: float, sd_r: float,
                  rng: np.random.Generator) -> dict[str, list]:
    """(t, x, y) errors of the refits on exact, exact + white noise and real observations."""
    fitcfg = FitConfig(ball_diameter_m=res.summary["diameter_m"],
                       exposure_s=res.summary["exposure_s"])
    camera = res.rectification.camera
    tt = truth.t_s.to_numpy()
    out: dict[str, list] = {"exact observations": [], "exact + white noise": [],
                            "real detections": []}
    for tr, exact, _, _ in throws:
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
           contact: dict[str, np.ndarray] | None = None,
           lit: dict[str, float] | None = None) -> str:
    """The printed summary of :func:`frame_residuals`, :func:`contact_bias`,
    :func:`lit_model` and :func:`bounce_errors`."""
    lines = []
    for name, m in (("near the floor", frames.z < LOW_M), ("higher", frames.z >= LOW_M)):
        f = frames[m]
        lines.append(f"  per frame, {name} ({len(f)}): bias du {f.du.mean():+.3f} dv "
                     f"{f.dv.mean():+.3f} px, sd {f.du.std():.3f} {f.dv.std():.3f} px; radius "
                     f"ratio {f.ratio.mean():.4f} (sd {f.ratio.std():.4f})")
    if contact is not None:
        lines.append(f"  bias sizes, rms less their noise (u px, v px, radius ratio; "
                     f"{int(contact['throws'][0])} throws, {int(contact['contacts'][0])} "
                     "contacts):")
        for key, what in (("constant", "throw-wide constant"),
                          ("height", "throw-wide, growing with height"),
                          ("contact", f"each contact's own (frames less than "
                                      f"{LOCAL_BIAS_HEIGHT_M} m above the contact, about the "
                                      "throw's fit)"),
                          ("contact_raw", "each contact's own, raw mean")):
            u, v, q = contact[key]
            lines.append(f"    {what}: {u:.3f} {v:.3f} px, {100 * q:.2f} %")
        if lit:
            a10, a50, a90 = np.percentile(frames.light_view_deg, [10, 50, 90])
            lines.append(f"    throw-wide constant along / across the throw's lit direction: "
                         f"{lit['rms_along']:.3f} {lit['rms_across']:.3f} px (the light "
                         f"{a50:.0f} degrees from the camera's view, 10-90 % of the frames "
                         f"{a10:.0f}-{a90:.0f}; the ball's radius {frames.r_px.median():.1f} px)")
            lines += lit_lines(lit)
        m, sd, rms = 1e3 * contact["lag"]
        lines.append(f"    delay (error along the motion / image speed, per throw): mean "
                     f"{m:.2f} ms, sd {sd:.2f} ms, rms less noise {rms:.2f} ms")
    lines.append(f"  refits ({sd_px:.2f} px white noise = the detections' own scatter):")
    for key, e in bounces.items():
        a = np.asarray(e).reshape(-1, 3)
        lines.append(f"    {key:22s} {len(a)} bounces: time RMS "
                     f"{1e3 * np.sqrt(np.mean(a[:, 0]**2)):.2f} ms, floor RMS "
                     f"{1e3 * np.sqrt(np.mean(a[:, 1]**2 + a[:, 2]**2)):.2f} mm (median "
                     f"{1e3 * np.median(np.hypot(a[:, 1], a[:, 2])):.2f} mm)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Pool the per-throw tables the benchmarks' ``--lit-table`` wrote and print
    :func:`lit_model` over all of them (the coefficients ``FitConfig`` takes)."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    ap.add_argument("tables", nargs="+", type=Path, help="CSV files of lit_throws")
    args = ap.parse_args(argv)
    tables = {p.stem: pd.read_csv(p) for p in args.tables}
    for name, t in tables.items():
        print(name)
        print("\n".join(lit_lines(lit_model(t))))
    print(f"pooled ({len(tables)} tables)")
    print("\n".join(lit_lines(lit_model(pd.concat(tables.values(), ignore_index=True)))))


if __name__ == "__main__":
    main()

r"""Table 4 metrics, and the statistics a reviewer asks for, with throw-bootstrap CIs.

The paper's Table 4 (one column per experiment, SI units):

``position_error``
    mean :math:`\|\vec p_{est} - \vec p_{true}\|` over the associated samples, m;
``position_error_var``
    its variance, m² (sample variance, ``ddof`` = :data:`DDOF` = 1);
``delta_v``
    mean of the truth's eq.-12 bound over the same samples, m/s;
``v_error``
    mean :math:`\|\vec v_{est} - \vec v_{true}\|`, m/s (the run's velocities, or the
    backward Euler difference of its positions as in §4.2);
``v_error_var``
    its variance, (m/s)², ``ddof`` = 1.

The Δv bound describes the truth, not the tracker: it is reported with the truth's own σ
(:data:`TRUTH_KEYS`) in a table of its own.

Then: N, median, RMSE and 95th percentile of both errors; per axis of frame G the mean
signed error (bias) and the RMSE; the error split along the camera ray (depth, which
dominates a monocular tracker) and across it (lateral); per range band — near < 1.5 m,
medium 1.5–2.5 m, far > 2.5 m from the camera to the *true* ball centre (the close, medium
and far cases of §1.2.2 with §1.2.3's 1.5–2.5 m working range) — N and the mean errors;
the errors per component divided by the truth's σ, with the share of components within 1σ
and 2σ (0.683 and 0.954 if the tracker were as good as the truth's error model).

Every metric has a bootstrap 95 % confidence interval (percentile method) resampled by
**throw**: samples within a throw are strongly correlated (one Kalman filter, one flight),
so resampling samples would give intervals far too narrow. Replicates are computed without
a Python loop over samples: each statistic is a ratio of per-throw sums (``np.bincount``)
weighted by the multinomial throw counts of each replicate; quantiles use per-throw
histograms on 2048 quantile bins of the pooled values (replicate quantiles are exact to
within one bin, i.e. 1/2048 of the distribution's mass).

Paired differences between two runs use the same resampled throws for both (the throws both
runs cover), so tracker A is better than B on the same throws when the CI of A − B excludes 0.

The resampling is :mod:`reports.bootstrap`'s (its References give the literature).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from reports.bootstrap import DDOF, Bootstrap, percentile_ci

RANGE_BANDS_M: tuple[tuple[str, float, float], ...] = (
    ("near", 0.0, 1.5), ("medium", 1.5, 2.5), ("far", 2.5, np.inf),
)
"""Range bands from the camera (§1.2.2–1.2.3): [lo, hi) in metres."""


def band_masks(range_m: NDArray[np.float64]) -> dict[str, NDArray[np.bool_]]:
    """Each range band's samples: ``{band: range_m in [lo, hi)}`` in the order of
    :data:`RANGE_BANDS_M` (a NaN range is in no band)."""
    r = np.asarray(range_m, dtype=np.float64)
    return {band: (r >= lo) & (r < hi) for band, lo, hi in RANGE_BANDS_M}


def range_text(lo: float, hi: float) -> str:
    """A band's range as people read it.

    Examples
    --------
    >>> [range_text(lo, hi) for _, lo, hi in RANGE_BANDS_M]
    ['< 1.5 m', '1.5–2.5 m', '≥ 2.5 m']
    """
    if lo == 0:
        return f"< {hi:g} m"
    return f"≥ {lo:g} m" if hi == np.inf else f"{lo:g}–{hi:g} m"

TABLE4_KEYS = ("position_error", "position_error_var", "delta_v", "v_error", "v_error_var")
"""The paper's Table 4 rows, in its order (the JSON's per-run keys)."""

TRACKER_KEYS = ("position_error", "position_error_var", "v_error", "v_error_var")
"""Table 4's rows that score the tracker (paired differences are of these)."""

TRUTH_KEYS = ("delta_v", "truth_sigma_position", "truth_sigma_velocity")
"""The truth's own error at the scored samples: a property of the truth, not of the tracker,
reported in a table of its own without confidence intervals."""

MIN_THROWS_FOR_CI = 5
"""A throw bootstrap on fewer throws gives intervals too unstable to trust (warned)."""


@dataclass(frozen=True)
class MetricSpec:
    """One metric: its ``key`` is its one name (stdout, tables, PDF, JSON); ``label`` says
    what it is (the tables' ``meaning`` column)."""

    key: str
    label: str
    unit: str
    group: str


def _specs() -> tuple[MetricSpec, ...]:
    s = [
        MetricSpec("position_error", "mean |p_est - p_true|", "m", "Table 4"),
        MetricSpec("position_error_var", "variance of |p_est - p_true| (ddof 1)", "m^2", "Table 4"),
        MetricSpec("v_error", "mean |v_est - v_true|", "m/s", "Table 4"),
        MetricSpec("v_error_var", "variance of |v_est - v_true| (ddof 1)", "(m/s)^2", "Table 4"),
        MetricSpec("n", "samples scored", "", "counts"),
        MetricSpec("n_velocity", "samples scored with a velocity", "", "counts"),
        MetricSpec("n_throws", "throws scored (the bootstrap's unit)", "", "counts"),
        MetricSpec("delta_v", "Δv bound (eq. 12), mean over the scored samples", "m/s",
                   "truth's own error"),
        MetricSpec("truth_sigma_position", "truth's 3-D position 1σ, median over the scored "
                   "samples", "m", "truth's own error"),
        MetricSpec("truth_sigma_velocity", "truth's 3-D velocity 1σ, median over the scored "
                   "samples", "m/s", "truth's own error"),
    ]
    for q in ("position", "v"):
        unit = "m" if q == "position" else "m/s"
        name = "position error" if q == "position" else "velocity error"
        s += [
            MetricSpec(f"{q}_error_median", f"{name}: median", unit, "distribution"),
            MetricSpec(f"{q}_error_rmse", f"{name}: RMSE", unit, "distribution"),
            MetricSpec(f"{q}_error_p95", f"{name}: 95th percentile", unit, "distribution"),
        ]
    for ax in "xyz":
        s += [
            MetricSpec(f"bias_{ax}", f"mean signed error along {ax}", "m", "per axis"),
            MetricSpec(f"rmse_{ax}", f"RMSE along {ax}", "m", "per axis"),
        ]
    s += [
        MetricSpec("along_ray_error", "mean |error along the camera ray|", "m", "camera ray"),
        MetricSpec("along_ray_bias", "mean signed error along the ray (+ too far)", "m",
                   "camera ray"),
        MetricSpec("lateral_error", "mean error across the ray", "m", "camera ray"),
    ]
    for band, lo, hi in RANGE_BANDS_M:
        rng = range_text(lo, hi)
        s += [
            MetricSpec(f"n_{band}", f"samples {band} ({rng})", "", "range band"),
            MetricSpec(f"position_error_{band}", f"position_error {band} ({rng})", "m",
                       "range band"),
            MetricSpec(f"v_error_{band}", f"v_error {band} ({rng})", "m/s", "range band"),
        ]
    for q in ("position", "v"):
        name = "position" if q == "position" else "velocity"
        s += [
            MetricSpec(f"{q}_z_median", f"{name} |error|/σ per component: median", "",
                       "σ-normalised"),
            MetricSpec(f"{q}_within_1sigma", f"{name}: share of components within 1σ", "",
                       "σ-normalised"),
            MetricSpec(f"{q}_within_2sigma", f"{name}: share of components within 2σ", "",
                       "σ-normalised"),
        ]
    return tuple(s)


METRICS: tuple[MetricSpec, ...] = _specs()
"""Every metric, in table order."""

SPEC_BY_KEY = {m.key: m for m in METRICS}


@dataclass(frozen=True)
class Associated:
    """One run's samples matched with the truth, in frame G.

    Attributes
    ----------
    t_s : ndarray, shape (N,)
        Truth-clock time of each sample.
    throw : ndarray of int, shape (N,)
    position_est_m, position_true_m : ndarray, shape (N, 3)
    velocity_est_mps, velocity_true_mps : ndarray, shape (N, 3)
        ``velocity_est_mps`` is NaN where the run gives no velocity.
    sigma_position_m, sigma_velocity_mps : ndarray, shape (N, 3)
        The truth's 1σ per component.
    delta_v_mps : ndarray, shape (N,)
    camera_g_m : ndarray, shape (3,)
        The camera centre (range and ray are measured from it).
    """

    t_s: NDArray[np.float64]
    throw: NDArray[np.int64]
    position_est_m: NDArray[np.float64]
    position_true_m: NDArray[np.float64]
    velocity_est_mps: NDArray[np.float64]
    velocity_true_mps: NDArray[np.float64]
    sigma_position_m: NDArray[np.float64]
    sigma_velocity_mps: NDArray[np.float64]
    delta_v_mps: NDArray[np.float64]
    camera_g_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("position_est_m", "position_true_m", "velocity_est_mps",
                     "velocity_true_mps", "sigma_position_m", "sigma_velocity_mps"):
            a = getattr(self, name)
            if np.shape(a) != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3), got {np.shape(a)}")
        for name in ("throw", "delta_v_mps"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {np.shape(getattr(self, name))}")

    @property
    def n(self) -> int:
        return len(self.t_s)

    def subset(self, mask: NDArray[np.bool_]) -> Associated:
        return Associated(
            self.t_s[mask], self.throw[mask], self.position_est_m[mask],
            self.position_true_m[mask], self.velocity_est_mps[mask],
            self.velocity_true_mps[mask], self.sigma_position_m[mask],
            self.sigma_velocity_mps[mask], self.delta_v_mps[mask], self.camera_g_m,
        )


@dataclass(frozen=True)
class Metric:
    """A value with its bootstrap CI (NaN when undefined)."""

    value: float
    ci_low: float = float("nan")
    ci_high: float = float("nan")


@dataclass(frozen=True)
class RunMetrics:
    """All metrics of one run: ``values[key]`` for each key of :data:`METRICS`."""

    values: dict[str, Metric]
    n_bootstrap: int
    ddof: int = DDOF

    def __getitem__(self, key: str) -> Metric:
        return self.values[key]


def per_sample(a: Associated) -> dict[str, NDArray[np.float64]]:
    """The per-sample quantities every metric is a statistic of (vectorised)."""
    e = a.position_est_m - a.position_true_m
    ev = a.velocity_est_mps - a.velocity_true_mps
    ray = a.position_true_m - np.asarray(a.camera_g_m, dtype=np.float64)
    rng = np.linalg.norm(ray, axis=1)
    u = ray / np.where(rng > 0, rng, 1.0)[:, None]
    along = np.einsum("ij,ij->i", e, u)
    with np.errstate(invalid="ignore", divide="ignore"):
        zp = np.abs(e) / np.where(a.sigma_position_m > 0, a.sigma_position_m, np.nan)
        zv = np.abs(ev) / np.where(a.sigma_velocity_mps > 0, a.sigma_velocity_mps, np.nan)
    return {
        "pe": np.linalg.norm(e, axis=1),
        "ve": np.linalg.norm(ev, axis=1),
        "e": e,
        "ev": ev,
        "range": rng,
        "along": along,
        "lateral": np.linalg.norm(e - along[:, None] * u, axis=1),
        "zp": zp,
        "zv": zv,
    }


def table4_replicates(
    a: Associated, boot: Bootstrap, q: dict[str, NDArray[np.float64]] | None = None
) -> dict[str, tuple[float, NDArray[np.float64]]]:
    """Point values and bootstrap replicates of the five Table 4 rows (``q``: :func:`per_sample`)."""
    q = per_sample(a) if q is None else q
    all_ = np.ones(a.n, bool)
    vmask = np.isfinite(q["ve"])
    dmask = np.isfinite(a.delta_v_mps)
    return {
        "position_error": boot.stat(q["pe"], all_, "mean"),
        "position_error_var": boot.stat(q["pe"], all_, "var"),
        "delta_v": boot.stat(np.where(dmask, a.delta_v_mps, 0.0), dmask, "mean"),
        "v_error": boot.stat(np.where(vmask, q["ve"], 0.0), vmask, "mean"),
        "v_error_var": boot.stat(np.where(vmask, q["ve"], 0.0), vmask, "var"),
    }


def compute_metrics(
    a: Associated, *, n_boot: int = 1000, seed: int = 0, level: float = 0.95
) -> RunMetrics:
    """Every metric of :data:`METRICS` for one run, with throw-bootstrap CIs.

    Parameters
    ----------
    a : Associated
    n_boot : int
        Bootstrap replicates (needs at least two throws; otherwise the CIs are NaN).
    seed : int
        Seed of the resampling (reproducible reports).
    level : float
        Confidence level.

    Examples
    --------
    >>> n = 400
    >>> t = np.linspace(0, 1, n); throw = (t > 0.5).astype(int)
    >>> true = np.column_stack([t, 2 + 0 * t, 0 * t]); est = true + [0.1, 0.0, 0.0]
    >>> v = np.tile([1.0, 0, 0], (n, 1)); s = np.full((n, 3), 0.05)
    >>> a = Associated(t, throw, est, true, v, v, s, s, np.full(n, 0.5))
    >>> m = compute_metrics(a, n_boot=50)
    >>> round(m["position_error"].value, 12), round(m["position_error_var"].value, 12), m["v_error"].value
    (0.1, 0.0, 0.0)
    >>> round(m["position_within_1sigma"].value, 4)   # x is 2σ off, y and z exact
    0.6667
    """
    rng = np.random.default_rng(seed)
    boot = Bootstrap.draw(a.throw, n_boot, rng)
    q = per_sample(a)
    out: dict[str, Metric] = {}

    def put(key, point_reps):
        point, reps = point_reps
        lo, hi = percentile_ci(reps, level)
        out[key] = Metric(float(point), lo, hi)

    for key, pr in table4_replicates(a, boot, q).items():
        put(key, pr)
    all_ = np.ones(a.n, bool)
    vmask = np.isfinite(q["ve"])
    ve0 = np.where(vmask, q["ve"], 0.0)
    out.update(n=Metric(float(a.n)), n_velocity=Metric(float(vmask.sum())),
               n_throws=Metric(float(len(np.unique(a.throw)))), **truth_sigma_metrics(a))
    for prefix, x, m in (("position", q["pe"], all_), ("v", ve0, vmask)):
        median, p95 = boot.quantiles(x, m, (0.5, 0.95))
        put(f"{prefix}_error_median", median)
        put(f"{prefix}_error_rmse", boot.stat(x, m, "rms"))
        put(f"{prefix}_error_p95", p95)
    for i, ax in enumerate("xyz"):
        put(f"bias_{ax}", boot.stat(q["e"][:, i], all_, "mean"))
        put(f"rmse_{ax}", boot.stat(q["e"][:, i], all_, "rms"))
    put("along_ray_error", boot.stat(np.abs(q["along"]), all_, "mean"))
    put("along_ray_bias", boot.stat(q["along"], all_, "mean"))
    put("lateral_error", boot.stat(q["lateral"], all_, "mean"))
    _band_metrics(out, put, boot, q, ve0, vmask)
    _sigma_metrics(put, boot, q)
    return RunMetrics(out, boot.n_boot)


def truth_sigma_metrics(a: Associated) -> dict[str, Metric]:
    """The truth's own σ at the scored samples: the median of its 3-D 1σ (no interval)."""
    out = {}
    for key, sig in (("truth_sigma_position", a.sigma_position_m),
                     ("truth_sigma_velocity", a.sigma_velocity_mps)):
        norm = np.sqrt(np.sum(sig**2, axis=1))
        norm = norm[np.isfinite(norm)]
        out[key] = Metric(float(np.median(norm)) if len(norm) else float("nan"))
    return out


def _band_metrics(out: dict, put, boot: Bootstrap, q: dict, ve0: NDArray[np.float64],
                  vmask: NDArray[np.bool_]) -> None:
    """N and the mean errors per range band (near, medium, far)."""
    for band, bm in band_masks(q["range"]).items():
        out[f"n_{band}"] = Metric(float(bm.sum()))
        put(f"position_error_{band}", boot.stat(q["pe"], bm, "mean"))
        put(f"v_error_{band}", boot.stat(ve0, bm & vmask, "mean"))


def _sigma_metrics(put, boot: Bootstrap, q: dict) -> None:
    """The errors in units of the truth's σ: median and the shares within 1σ and 2σ."""
    for prefix, z in (("position", q["zp"]), ("v", q["zv"])):
        # pool the three components: each sample contributes up to three |e_k| / σ_k
        zf = z.ravel()
        zm = np.isfinite(zf)
        zc = np.where(zm, zf, 0.0)
        pooled = boot.repeated(3)
        put(f"{prefix}_z_median", pooled.quantiles(zc, zm, (0.5,))[0])
        put(f"{prefix}_within_1sigma", pooled.stat((zc <= 1).astype(float), zm, "mean"))
        put(f"{prefix}_within_2sigma", pooled.stat((zc <= 2).astype(float), zm, "mean"))


@dataclass(frozen=True)
class PairedDifference:
    """Metric(run_a) − metric(run_b) on the throws both runs cover (:data:`TABLE4_KEYS`; the
    report shows those of :data:`TRACKER_KEYS`: the truth's Δv is no property of a tracker)."""

    run_a: str
    run_b: str
    throws: tuple
    values: dict[str, Metric]

    def verdict(self, key: str) -> str:
        m = self.values[key]
        if not np.isfinite(m.ci_low):
            return "no CI"
        if m.ci_high < 0:
            return f"{self.run_a} lower"
        if m.ci_low > 0:
            return f"{self.run_b} lower"
        return "not significant"


def paired_difference(
    a: Associated, b: Associated, name_a: str, name_b: str, *, n_boot: int = 1000,
    seed: int = 0, level: float = 0.95,
) -> PairedDifference:
    """Table 4 metrics of ``a`` minus those of ``b``, resampling the common throws jointly.

    Examples
    --------
    >>> n = 300
    >>> t = np.linspace(0, 1, n); throw = np.minimum((t * 3).astype(int), 2)
    >>> true = np.column_stack([t, 2 + 0 * t, 0 * t]); v = np.tile([1.0, 0, 0], (n, 1))
    >>> s = np.full((n, 3), 0.05); dv = np.full(n, 0.5)
    >>> a = Associated(t, throw, true + [0.1, 0, 0], true, v, v, s, s, dv)
    >>> b = Associated(t, throw, true + [0.3, 0, 0], true, v, v, s, s, dv)
    >>> d = paired_difference(a, b, "A", "B", n_boot=100)
    >>> round(d.values["position_error"].value, 12), d.verdict("position_error")
    (-0.2, 'A lower')
    """
    common = np.intersect1d(np.unique(a.throw), np.unique(b.throw))
    rng = np.random.default_rng(seed)
    boot_a = Bootstrap.draw(a.throw, n_boot, rng, throws=common)
    boot_b = boot_a.for_samples(b.throw)
    ra, rb = table4_replicates(a, boot_a), table4_replicates(b, boot_b)
    values = {}
    for key in TABLE4_KEYS:  # delta_v too, for the JSON's readers; the tables show TRACKER_KEYS
        pa, reps_a = ra[key]
        pb, reps_b = rb[key]
        lo, hi = percentile_ci(reps_a - reps_b, level) if boot_a.n_boot else (float("nan"),) * 2
        values[key] = Metric(pa - pb, lo, hi)
    return PairedDifference(name_a, name_b, tuple(common.tolist()), values)

"""Benchmark of ``estimate``: truth sampling throughput and propagation versus Monte Carlo.

Run: ``.venv/bin/python benchmarks/bench_estimate.py [--samples 1000000]``. Prints ratios
measured side by side in one run (never absolute claims):

1. vectorised :func:`estimate.truth.estimate_truth` (states, Jacobians, sigmas, bounds) per
   sample, against a per-sample Python loop over hitme.ballistics (states only) — the naive
   way to evaluate eq. 10 at a tracker's timestamps;
2. first-order propagation against the Monte Carlo it replaces (2000 draws), with the largest
   relative σ difference;
3. the drag model's cost relative to the drag-free one.
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd
from timing import best_of

from estimate.truth import TruthConfig, assign_flights, estimate_truth
from hitme.ballistics import flight_position, flight_velocity


def experiment(throws: int = 20, bounces: int = 5, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows, t = [], 0.0
    for th in range(1, throws + 1):
        tau = rng.uniform(0.8, 1.2)
        for b in range(1, bounces + 1):
            rows.append((th, b, t, rng.uniform(0, 4), rng.uniform(0, 4)))
            if b < bounces:
                t += tau
                tau *= 0.75
        t += 1.0
    df = pd.DataFrame(rows, columns=["throw", "bounce", "t_s", "x_m", "y_m"])
    return df.assign(sigma_t_s=0.004, sigma_x_m=0.005, sigma_y_m=0.005)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    args = ap.parse_args()
    bounces = experiment()
    t_end = bounces["t_s"].max()
    t = np.linspace(0.0, t_end, args.samples)

    fast = best_of(lambda: estimate_truth(bounces, t), 2)[0]
    res = estimate_truth(bounces, t)
    n_in = len(res.samples)

    flights = res.flights
    naive_t = t[:: max(1, args.samples // 20000)]

    def naive() -> None:
        which = assign_flights(flights, naive_t)
        for ti, f in zip(naive_t, which, strict=True):
            if f < 0:
                continue
            fl = flights[f]
            s = ti - fl.t0_s
            flight_position(fl.x0_m, fl.x1_m, fl.tau_s, s)
            flight_velocity(fl.x0_m, fl.x1_m, fl.tau_s, s)

    slow = best_of(naive, 1)[0]
    per_fast = fast / len(t)
    per_slow = slow / len(naive_t)
    print(f"truth at {len(t)} timestamps ({n_in} inside flights): "
          f"{fast:.2f} s, {1e6 * per_fast:.2f} us/sample with sigmas and bounds")
    print(f"naive per-sample loop (states only, {len(naive_t)} samples): "
          f"{1e6 * per_slow:.1f} us/sample -> vectorised is {per_slow / per_fast:.0f}x faster")

    small = estimate_truth(bounces, rate_hz=100)
    lin = best_of(lambda: estimate_truth(bounces, rate_hz=100))[0]
    mc_time = best_of(lambda: small.check_monte_carlo(2000, seed=1), 1)[0]
    mc = small.check_monte_carlo(2000, seed=1).monte_carlo
    print(f"propagation for {len(small.samples)} samples: {lin * 1e3:.1f} ms; Monte Carlo "
          f"(2000 draws, {mc.samples} samples): {mc_time * 1e3:.0f} ms ({mc_time / lin:.0f}x); "
          f"|σ_mc/σ_lin - 1| median {100 * mc.median_rel_sigma_diff:.2f}%, max "
          f"{100 * mc.max_rel_sigma_diff:.2f}% over {6 * mc.samples} components "
          f"(MC noise ~{100 * mc.expected_rel_noise:.1f}% each)")

    drag = best_of(lambda: estimate_truth(bounces, rate_hz=100,
                                          config=TruthConfig(drag_per_m=0.02)), 1)[0]
    print(f"drag model (RK4 shooting, finite-difference Jacobians): {drag / lin:.0f}x the "
          "drag-free cost")


if __name__ == "__main__":
    main()

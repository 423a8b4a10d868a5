"""Throughput of `grid validate`: vectorised Monte Carlo vs a per-throw loop of eq. 10.

Both run in this process, side by side, on the same machine state; the figure that matters is the
ratio (absolute rates drift on a shared machine).

    python benchmarks/bench_grid.py [--throws 1000000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from grid.design import DesignInputs
from grid.validate import validate_bound
from hitme.ballistics import flight_velocity


def loop_baseline(n: int, size_m: float, dx: float, inputs: DesignInputs, seed: int = 0) -> np.ndarray:
    """The straightforward implementation: one throw at a time through hitme.ballistics."""
    rng = np.random.default_rng(seed)
    out = np.empty(n)
    for i in range(n):
        x0 = np.r_[rng.uniform(0, size_m, 2), 0.0]
        x1 = np.r_[rng.uniform(0, size_m, 2), 0.0]
        tau = inputs.flight_time_s * (1 + rng.uniform(-0.1, 0.1))
        d0 = np.r_[rng.uniform(-dx, dx, 2), 0.0]
        d1 = np.r_[rng.uniform(-dx, dx, 2), 0.0]
        dt = rng.uniform(-inputs.timing_error_s, inputs.timing_error_s)
        t = 0.5 * tau
        v_true = flight_velocity(x0, x1, tau, t, inputs.g)
        v_est = flight_velocity(x0 + d0, x1 + d1, tau + dt, t, inputs.g)
        out[i] = np.linalg.norm(v_est - v_true)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--throws", type=int, default=1_000_000)
    ap.add_argument("--loop-throws", type=int, default=20_000)
    args = ap.parse_args()
    inputs = DesignInputs()
    t0 = time.perf_counter()
    validate_bound(4.0, 40, inputs, throws=args.throws, seed=0)
    t_vec = time.perf_counter() - t0
    t0 = time.perf_counter()
    loop_baseline(args.loop_throws, 4.0, 0.1, inputs)
    t_loop = time.perf_counter() - t0
    rate_vec = args.throws / t_vec
    rate_loop = args.loop_throws / t_loop
    print(f"grid validate, vectorised : {rate_vec:12,.0f} throws/s ({args.throws:,} throws in {t_vec:.2f} s)")
    print(f"per-throw loop of eq. 10  : {rate_loop:12,.0f} throws/s ({args.loop_throws:,} throws)")
    print(f"speed-up (ratio)          : {rate_vec / rate_loop:12.0f}x")


if __name__ == "__main__":
    main()

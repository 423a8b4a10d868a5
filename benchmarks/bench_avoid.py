"""Decision-method timing (paper §2.3, Table 1), measured side by side in one run.

Baseline: the paper's 'optimal' method by gradient descent, one trajectory at a time
(:func:`avoid.decisions.optimal.closest_point_gradient_descent`, plain Python floats). Against
it, on the same seeded throws:

- the exact closest point (closed-form cubic), vectorised over all trajectories, plus the
  direction: the 'optimal' method as this project implements it;
- the parallelepipedic method (R = 0.2 and R = 0), vectorised;
- the exact method called once per trajectory (a robot deciding one ball at a time: numpy's
  per-call overhead instead of the batch throughput).

The gradient descent's cost per decision does not depend on the batch, so it is timed on the
first ``--baseline`` throws (best of ``--repeats`` too) to keep the run short and the
comparison fair on a loaded machine.

Prints seconds per decision and the speed-up over the baseline. Machines here are noisy: the
ratios, measured in the same run, are what to quote; each vectorised timing is the best of
``--repeats`` runs. The paper reports the gradient descent 100 times slower than the
"intersection" (parallelepipedic) method.

Usage::

    .venv/bin/python benchmarks/bench_avoid.py [--trajectories 48020] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from timing import best_of

from avoid.decisions import (
    closest_point,
    closest_point_gradient_descent,
    decide_optimal,
    decide_parallelepiped,
    optimal_direction,
)
from avoid.trajectories import draw_throws


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectories", type=int, default=48020)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--theta", type=float, default=0.3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline", type=int, default=5000,
                    help="trajectories for the gradient-descent timing (best of --repeats)")
    ap.add_argument("--single", type=int, default=2000,
                    help="trajectories for the one-call-per-trajectory timing")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    n = args.trajectories
    p0, v0 = draw_throws(n, np.random.default_rng(args.seed))

    def exact():
        cp = closest_point(p0, v0)
        return optimal_direction(cp.r_m, cp.v_mps, args.theta)

    nb = min(args.baseline, n)

    def gradient():
        cp = closest_point_gradient_descent(p0[:nb], v0[:nb])
        return optimal_direction(cp.r_m, cp.v_mps, args.theta)

    k = min(args.single, n)

    def exact_single():
        for i in range(k):
            decide_optimal(p0[i], v0[i], args.theta)

    rows = {
        "optimal_gradient_descent (baseline, per trajectory)": best_of(gradient, args.repeats)[0] / nb,
        "optimal_exact (vectorised)": best_of(exact, args.repeats)[0] / n,
        "parallelepiped_R0.2 (vectorised)":
            best_of(lambda: decide_parallelepiped(p0, v0, 0.2), args.repeats)[0] / n,
        "parallelepiped_R0 (vectorised)":
            best_of(lambda: decide_parallelepiped(p0, v0, 0.0), args.repeats)[0] / n,
        "optimal_exact (one call per trajectory)": best_of(exact_single, 1)[0] / k,
    }
    base = rows["optimal_gradient_descent (baseline, per trajectory)"]
    if args.json:
        print(json.dumps({"trajectories": n, "seed": args.seed,
                          "seconds_per_decision": rows,
                          "speedup_over_gradient_descent": {k_: base / t for k_, t in
                                                            rows.items()}}, indent=2))
        return
    print(f"{n} throws (seed {args.seed}), θ = {args.theta}; seconds per decision, "
          f"speed-up over the gradient descent")
    width = max(len(r) for r in rows)
    for name, t in rows.items():
        print(f"  {name:<{width}}  {t:10.3e} s   {base / t:8.1f}x")
    batch = {name: t * n for name, t in rows.items() if "vectorised" in name}
    print("all trajectories in one call: "
          + ", ".join(f"{name.split(' ')[0]} {t * 1e3:.1f} ms" for name, t in batch.items()))


if __name__ == "__main__":
    main()

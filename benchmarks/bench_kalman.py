"""The §1.5 Kalman filter against filterpy on the same model and data, side by side.

    python benchmarks/bench_kalman.py [--steps 5000] [--repeats 3]

Both filters run the paper's six-state model with the variable-Δτ transition on the same
measurements (variable frame rate); the figure to quote is the ratio of their step rates, measured
in one run. Their states agree to 1e-9 (tests/test_track_kalman.py checks it; printed here too).
"""

from __future__ import annotations

import argparse

import numpy as np
from filterpy.kalman import KalmanFilter
from timing import best_of

from track.kalman import predict, update
from track.models import PaperModel


def measurements(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    dt = 1 / 30 + rng.uniform(-0.01, 0.01, n)
    t = np.concatenate([[0.0], np.cumsum(dt[:-1])])
    p = np.column_stack([0.5 * np.sin(t), 3.0 - 0.1 * t, 1.0 + 0.3 * np.cos(3 * t)])
    return t, p + rng.normal(0, [0.02, 0.06, 0.02], (n, 3))


def run_ours(model: PaperModel, t: np.ndarray, z: np.ndarray) -> np.ndarray:
    state = model.initiate(z[0], z[1], t[1] - t[0], t[1])
    out = np.empty((len(t) - 2, 6))
    for k in range(2, len(t)):
        dt, dt_prev = t[k] - t[k - 1], t[k - 1] - t[k - 2]
        pred = predict(state, model.transition(dt, dt_prev), model.process_noise(dt, dt_prev),
                       model.known_input(dt), t[k])
        state = update(pred, z[k], model.H, model.R)
        out[k - 2] = state.x
    return out


def run_filterpy(model: PaperModel, t: np.ndarray, z: np.ndarray) -> np.ndarray:
    kf = KalmanFilter(dim_x=6, dim_z=3)
    s0 = model.initiate(z[0], z[1], t[1] - t[0], t[1])
    kf.x, kf.P, kf.H, kf.R = s0.x.reshape(6, 1).copy(), s0.P.copy(), model.H.copy(), model.R.copy()
    out = np.empty((len(t) - 2, 6))
    for k in range(2, len(t)):
        dt, dt_prev = t[k] - t[k - 1], t[k - 1] - t[k - 2]
        kf.predict(F=model.transition(dt, dt_prev), Q=model.process_noise(dt, dt_prev))
        kf.update(z[k].reshape(3, 1))
        out[k - 2] = kf.x.ravel()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    model = PaperModel()
    t, z = measurements(args.steps)
    t_ours, x_ours = best_of(lambda: run_ours(model, t, z), args.repeats)
    t_fp, x_fp = best_of(lambda: run_filterpy(model, t, z), args.repeats)
    n = len(t) - 2
    print(f"{n} filter steps, paper model (§1.5), best of {args.repeats}")
    print(f"track.kalman     {n / t_ours:10.0f} steps/s")
    print(f"filterpy         {n / t_fp:10.0f} steps/s")
    print(f"ratio ours / filterpy (speed): {t_fp / t_ours:.2f}x")
    print(f"largest state difference: {np.max(np.abs(x_ours - x_fp)):.2e}")


if __name__ == "__main__":
    main()

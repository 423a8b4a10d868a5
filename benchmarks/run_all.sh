#!/usr/bin/env bash
# Every benchmark, one after the other; each prints ratios measured side by side in one run.
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-python}
for b in bench_grid bench_avoid bench_estimate bench_report bench_simulate bench_kalman bench_track bench_annotate bench_rolling_shutter bench_review_serve bench_campaign bench_calibration bench_grid_survey; do
    echo "== benchmarks/$b.py"
    "$py" "benchmarks/$b.py"
    echo
done

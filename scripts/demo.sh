#!/usr/bin/env bash
# The main job on the bundled sample (data/sample/, made by `simulate experiment --preset small
# --seed 1`): the whole pipeline, from the overhead and webcam footage to a Table 4-style report.
set -euo pipefail
out=${1:-demo-out}
sample=data/sample
rm -rf "$out"   # the demo's own output folder, recreated on every run
mkdir -p "$out"

echo "== 1. grid design: the paper's optimum at 30 fps"
grid design --fps 30

echo
echo "== 2. annotate: bounces from the overhead footage, rectified with the AprilTag grid"
annotate bounces "$sample/overhead.mp4" --grid "$sample/grid.json" \
    --camera "$sample/overhead_camera.yaml" --ball-diameter 0.17 -o "$out/bounces.csv"

echo
echo "== 2b. annotate review: the review sheet a person checks (the bounces least sure of first)"
annotate review "$out/bounces.csv" --video "$sample/overhead.mp4" --grid "$sample/grid.json" \
    --camera "$sample/overhead_camera.yaml" --sheet "$out/review.pdf"

echo
echo "== 3. track: the paper's tracker, and the gravity-aware filter with RTS smoothing"
track run "$sample/webcam.mp4" --camera "$sample/webcam_camera.yaml" -o "$out/run_paper.csv"
track run "$sample/webcam.mp4" --camera "$sample/webcam_camera.yaml" --filter gravity --smooth \
    -o "$out/run_gravity.csv"

echo
echo "== 4. estimate: ballistic truth at the tracker's timestamps, with error bars"
estimate truth "$out/bounces.csv" --at "$out/run_paper.csv" --ball-diameter 0.17 \
    -o "$out/truth.csv"

echo
echo "== 5. report: Table 4 for both trackers against the annotated truth"
# The simulator's two cameras share one clock (scene.json: clock_offset_s = 0). With
# --estimate-offset the report would fit the offset, and absorb each tracker's latency into it.
report compare "$out/run_paper.csv" "$out/run_gravity.csv" --bounces "$out/bounces.csv" \
    --ball-diameter 0.17 --camera "$sample/webcam_camera.yaml" --time-offset 0 \
    -o "$out/report.pdf" --json-out "$out/metrics.json" --table "$out/table.md" \
    --preview "$out/report-page1.png"
cat "$out/table.md"

echo
echo "== 6. avoid: the decision methods of §2 (Tables 1-3, 5000 trajectories)"
avoid compare --trajectories 5000 --baseline-trajectories 500

echo
echo "demo outputs in $out/: bounces.csv review.pdf run_paper.csv run_gravity.csv truth.csv report.pdf metrics.json table.md"

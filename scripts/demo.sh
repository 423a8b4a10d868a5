#!/usr/bin/env bash
# The main job on the bundled sample (data/sample/): every stage of the pipeline in turn.
set -euo pipefail
out=${1:-demo-out}
mkdir -p "$out"
echo "== grid design --fps 30"
grid design --fps 30

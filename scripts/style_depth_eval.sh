#!/usr/bin/env bash
# Scores mono_depth per appearance style on test seeds (README, "Depth network"): for
# each style and scene (the face-on `wall` included), renders a 40-frame test-seed
# sequence, runs mono_depth offline with the given weights (default: the shipped ones)
# and prints the relief slope and the median-scaled Abs Rel of the prediction and of a
# flat depth on the same frames.
#   scripts/style_depth_eval.sh [WEIGHTS]
# Needs .venv (scripts/test.sh creates it). Bags go to ${DATA:-/tmp/metriscope_styles}.
set -euo pipefail
cd "$(dirname "$0")/.."
weights=${1:-weights/mono_depth_sim.safetensors}
cargo build --locked -p metriscope -p mono_depth
bin=target/debug
data=${DATA:-/tmp/metriscope_styles}
mkdir -p "$data"
for style in mottled glossy fatty; do
  seed=5601  # the same surfaces and motions for every style (5601–5604)
  for sc in abdomen folds cavity wall; do
    bag="$data/${style}_${sc}_$seed.mcap"
    [ -f "$bag" ] || $bin/metriscope sim --scenario $sc --style $style --seed $seed --frames 40 \
      --out "$bag" > /dev/null
    $bin/mono_depth --input "$bag" --output "$data/pred_${style}_${sc}.mcap" \
      --ros-args -p weights:="$weights" 2> /dev/null
    printf '%-8s %-8s seed %s: ' $style $sc $seed
    .venv/bin/python scripts/depth_relief.py "$data/pred_${style}_${sc}.mcap" "$bag"
    seed=$((seed + 1))
  done
done

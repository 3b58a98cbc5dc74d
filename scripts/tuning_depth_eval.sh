#!/usr/bin/env bash
# Scores depth weights on the tuning scenes that compared the stage-3 weights with the
# shipped ones (docs/decisions/0007-held-out-style-and-face-on-views.md): mottled and
# glossy × abdomen 1201, folds 1202, cavity 1203, wall 1204–1207, 40 frames each. Prints
# the relief slope and the median-scaled Abs Rel of the prediction and of a flat depth.
#   scripts/tuning_depth_eval.sh [WEIGHTS]
# Needs .venv (scripts/test.sh creates it). Bags go to ${DATA:-/tmp/metriscope_tuning}.
set -euo pipefail
cd "$(dirname "$0")/.."
weights=${1:-weights/mono_depth_sim.safetensors}
cargo build --locked -p metriscope -p mono_depth
bin=target/debug
data=${DATA:-/tmp/metriscope_tuning}
mkdir -p "$data"
for style in mottled glossy; do
  for scene in abdomen:1201 folds:1202 cavity:1203 wall:1204 wall:1205 wall:1206 wall:1207; do
    sc=${scene%:*} seed=${scene#*:}
    bag="$data/${style}_${sc}_$seed.mcap"
    [ -f "$bag" ] || $bin/metriscope sim --scenario $sc --style $style --seed $seed --frames 40 \
      --out "$bag" > /dev/null
    $bin/mono_depth --input "$bag" --output "$data/pred.mcap" \
      --ros-args -p weights:="$weights" 2> /dev/null
    printf '%-8s %-8s seed %s: ' $style $sc $seed
    .venv/bin/python scripts/depth_relief.py "$data/pred.mcap" "$bag"
  done
done

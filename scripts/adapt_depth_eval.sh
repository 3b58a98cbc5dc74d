#!/usr/bin/env bash
# Self-supervised adaptation to a style the weights never saw (README, "Depth network"):
# renders unlabeled `fatty` footage (training seeds 300–307, the four scenes twice, 80
# frames at 25 fps), fine-tunes the given weights (default: the shipped ones) on it with
# the photometric loss and appearance flow — no ground truth is read — then scores the
# weights before and after on eight `fatty` test scenes (seeds 5811–5818, 40 frames each):
# median-scaled Abs Rel, a flat depth's on the same frames, and the relief slope.
#   scripts/adapt_depth_eval.sh [WEIGHTS]
# Settings are the ones a user would start with, fixed before any run (nothing is chosen
# on the test scenes). About 20 min of training on 2 cores. Needs .venv (scripts/test.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
weights=${1:-weights/mono_depth_sim.safetensors}
cargo build --locked -p metriscope -p mono_depth
bin=target/debug
data=${DATA:-/tmp/metriscope_adapt}
run=${RUN:-runs/adapt_fatty}
mkdir -p "$data"
scenes=(wall abdomen folds cavity wall abdomen folds cavity)
for k in 0 1 2 3 4 5 6 7; do
  f="$data/unlabeled_${scenes[$k]}_$((300 + k)).mcap"
  [ -f "$f" ] || $bin/metriscope sim --scenario ${scenes[$k]} --style fatty --seed $((300 + k)) \
    --frames 80 --out "$f" > /dev/null
  f="$data/test_${scenes[$k]}_$((5811 + k)).mcap"
  [ -f "$f" ] || $bin/metriscope sim --scenario ${scenes[$k]} --style fatty --seed $((5811 + k)) \
    --frames 40 --out "$f" > /dev/null
done
rm -f "$data"/*.surface.ply
$bin/metriscope train depth --supervision photometric --appearance-flow --frame-stride 4 \
  --lr 1e-5 --epochs 1 --arch fast --width 320 --height 256 --init "$weights" \
  --bags "$data"/unlabeled_*.mcap --out "$run"
for w in "$weights" "$run/depth.safetensors"; do
  echo "== $w"
  for k in 0 1 2 3 4 5 6 7; do
    bag="$data/test_${scenes[$k]}_$((5811 + k)).mcap"
    $bin/mono_depth --input "$bag" --output "$data/pred.mcap" --ros-args -p weights:="$w" 2> /dev/null
    printf '%-8s seed %s: ' ${scenes[$k]} $((5811 + k))
    .venv/bin/python scripts/depth_relief.py "$data/pred.mcap" "$bag"
  done
done

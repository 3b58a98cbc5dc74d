#!/usr/bin/env bash
# Regenerates weights/mono_depth_sim.safetensors (README, "Depth network"): renders the
# training and validation sequences with the simulator (48 training bags: 3 scenes ×
# seeds 100–115, 24 frames at 2 fps so consecutive frames are different views; held-out
# validation seeds 901–903), then trains DepthNet `fast` at 320×256 against the
# simulator's depth with the scale-invariant loss in two stages: 6 epochs with edge-aware
# smoothness (the first loss we used), then 2 epochs fine-tuned with gradient
# matching, which restores relief the first stage flattened. About 45 + 10·2 min on
# 2 cores, plus ~1 min of rendering; the bags (~550 MB) go to ${DATA:-/tmp/metriscope_train}.
# (scripts/train_styles_stage3.sh is a third stage on more styles and scenes that was
# tried and not shipped.)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p metriscope
bin=target/release/metriscope
data=${DATA:-/tmp/metriscope_train}
run=${RUN:-runs/mono_depth_sim}
mkdir -p "$data"
for sc in abdomen folds cavity; do
  for s in $(seq 100 115); do
    [ -f "$data/train_${sc}_$s.mcap" ] ||
      $bin sim --scenario $sc --seed $s --frames 24 --fps 2 --out "$data/train_${sc}_$s.mcap" > /dev/null
  done
done
i=1
for sc in abdomen folds cavity; do
  [ -f "$data/val_$sc.mcap" ] ||
    $bin sim --scenario $sc --seed 90$i --frames 40 --fps 5 --out "$data/val_$sc.mcap" > /dev/null
  i=$((i + 1))
done
rm -f "$data"/*.surface.ply
$bin train depth --supervision depth --arch fast --bags "$data"/train_*.mcap \
  --val-bag "$data/val_abdomen.mcap" --out "$run/stage1" --width 320 --height 256 --epochs 6 \
  --lr 1e-3 --gradient-matching 0 --depth-smoothness 1e-3
$bin train depth --supervision depth --arch fast --bags "$data"/train_*.mcap \
  --val-bag "$data/val_abdomen.mcap" --out "$run/stage2" --width 320 --height 256 \
  --epochs 2 --lr 3e-4 --init "$run/stage1/depth.safetensors"
mkdir -p weights
cp "$run/stage2/depth.safetensors" weights/mono_depth_sim.safetensors
echo "weights/mono_depth_sim.safetensors updated from $run/stage2"

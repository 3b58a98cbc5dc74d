#!/usr/bin/env bash
# The third training stage that was tried and NOT shipped (README, "Depth network";
# docs/decisions/0007-held-out-style-and-face-on-views.md): fine-tunes the given weights
# (default: the shipped ones, i.e. stage 2 of scripts/train_weights.sh) for 3 epochs at
# lr 3e-4 against the simulator's depth on two styles (mottled, glossy; `fatty` is held
# out) × four scenes (the face-on `wall` included) × training seeds 200–211 (96 bags of
# 24 frames at 2 fps, 2 304 frames), with the illumination augmentation on 80 % of the
# frames. Validation: glossy wall, seed 904. Writes $RUN/stage3 (default
# runs/mono_depth_sim/stage3) and leaves weights/ alone. 56 min on 2 cores (2.1 steps/s,
# dev profile), plus ~1 min of rendering; the bags (~900 MB) go to
# ${DATA:-/tmp/metriscope_train}.
#   scripts/train_styles_stage3.sh [INIT_WEIGHTS]
set -euo pipefail
cd "$(dirname "$0")/.."
init=${1:-weights/mono_depth_sim.safetensors}
cargo build --locked -p metriscope
bin=target/debug/metriscope
data=${DATA:-/tmp/metriscope_train}
run=${RUN:-runs/mono_depth_sim}
mkdir -p "$data"
for style in mottled glossy; do
  for sc in abdomen folds cavity wall; do
    for s in $(seq 200 211); do
      f="$data/styled_${style}_${sc}_$s.mcap"
      [ -f "$f" ] || $bin sim --scenario $sc --style $style --seed $s --frames 24 --fps 2 \
        --out "$f" > /dev/null
    done
  done
done
[ -f "$data/val_glossy_wall.mcap" ] ||
  $bin sim --scenario wall --style glossy --seed 904 --frames 40 --fps 5 \
    --out "$data/val_glossy_wall.mcap" > /dev/null
rm -f "$data"/*.surface.ply
$bin train depth --supervision depth --arch fast --bags "$data"/styled_*.mcap \
  --val-bag "$data/val_glossy_wall.mcap" --out "$run/stage3" --width 320 --height 256 \
  --epochs 3 --lr 3e-4 --illumination-jitter 0.8 --init "$init"

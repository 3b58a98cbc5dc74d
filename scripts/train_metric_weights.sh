#!/usr/bin/env bash
# Makes weights/metric_depth_sim.safetensors, the metric student (README, "Metric depth"):
# renders unlabelled training sequences of the two training styles (mottled, glossy; the
# four scenes; training seeds 200–202; 120 frames at 25 fps with the simulator's real-arm
# kinematic error), builds their ensemble labels with `metriscope labels ensemble` (the
# scale from the stereo chain, as ddso_scale ships; SCALE_SOURCE=ddso for DDSO's; no
# ground truth is read, labels.json scores them against it afterwards), and trains the
# student from the shipped relative weights with `metriscope train metric`, validated on
# validation seed 910. `fatty` is never used here.
#   scripts/train_metric_weights.sh            # LABELS_ONLY=1: stop after the labels
# Bags and runs go to ${DATA:-/tmp/metriscope_metric}; about 60 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked -p metriscope
bin=target/debug
data=${DATA:-/tmp/metriscope_metric}
mkdir -p "$data/train"
for style in mottled glossy; do
  for sc in abdomen folds cavity wall; do
    for seed in 200 201 202; do
      f="$data/train/${style}_${sc}_$seed.mcap"
      [ -f "$f" ] || $bin/metriscope sim --scenario $sc --style $style --seed $seed \
        --frames 120 --out "$f" > /dev/null
    done
  done
done
val="$data/val_abdomen_910.mcap"
[ -f "$val" ] || $bin/metriscope sim --scenario abdomen --seed 910 --frames 40 --out "$val" > /dev/null
rm -f "$data"/train/*.surface.ply "$data"/*.surface.ply
source=${SCALE_SOURCE:-kinematic_stereo}
labels="$data/labels_$source"
[ -f "$labels/labels.json" ] || $bin/metriscope labels ensemble --scale-source "$source" \
  --bags "$data"/train/*.mcap --out "$labels" | tee "$data/labels_$source.log"
[ -z "${LABELS_ONLY:-}" ] || exit 0
$bin/metriscope train metric --labels "$labels" --out "$data/run" --val-bag "$val" \
  --init weights/mono_depth_sim.safetensors --epochs 2 --lr 1e-4 --width 320 --height 256 \
  | tee "$data/train.log"
cp "$data/run/depth.safetensors" weights/metric_depth_sim.safetensors
cp "$data/run/loss.png" docs/images/metric_depth_sim_loss.png
cp "$data/run/val_abs_rel.png" docs/images/metric_depth_sim_val.png
ls -l weights/metric_depth_sim.safetensors

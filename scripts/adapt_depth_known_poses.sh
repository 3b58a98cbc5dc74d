#!/usr/bin/env bash
# Self-supervised adaptation to an unseen style with the robot's poses (README, "Depth
# network"): as scripts/adapt_depth_eval.sh, but the unlabeled `fatty` footage carries
# /kinematics/camera_pose (the kinematics node's output from the noisy joint states) and
# training takes each warp's rotation and translation direction from it
# (`--pose-topic`), PoseNet only the depth's unit. No ground truth is read. The weights
# before and after are scored on eight fresh `fatty` test scenes (seeds 5841–5848, 40
# frames each): median-scaled Abs Rel, a flat depth's on the same frames, relief slope.
#   [STRIDE=4] [EPOCHS=1] [TUNING=1] scripts/adapt_depth_known_poses.sh [WEIGHTS]
# Settings are the first script's (stride 4, lr 1e-5, one epoch, appearance flow), fixed
# before the run; the poses are used without a time offset (the simulator's latency,
# 0–50 ms per seed, is left in, as a user without ddso_scale's offset would have it).
# STRIDE and EPOCHS change the frame stride and the epochs for tuning runs; TUNING=1
# scores on the `fatty` tuning seeds 1401–1408 instead of the test seeds
# (docs/results/self-supervised-adaptation.md), where settings may be chosen.
# About 30 min of training on 2 cores. Needs .venv (scripts/test.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
weights=${1:-weights/mono_depth_sim.safetensors}
cargo build --locked -p metriscope -p mono_depth
bin=target/debug
data=${DATA:-/tmp/metriscope_adapt_poses}
run=${RUN:-runs/adapt_fatty_poses}
mkdir -p "$data"
stride=${STRIDE:-4}
epochs=${EPOCHS:-1}
score_seed=5841 score_name=test
if [ "${TUNING:-0}" = 1 ]; then
  score_seed=1401 score_name=tuning
fi
scenes=(wall abdomen folds cavity wall abdomen folds cavity)
for k in 0 1 2 3 4 5 6 7; do
  f="$data/unlabeled_${scenes[$k]}_$((300 + k)).mcap"
  [ -f "$f" ] || $bin/metriscope sim --scenario ${scenes[$k]} --style fatty --seed $((300 + k)) \
    --frames 80 --kinematic-pose --out "$f" > /dev/null
  f="$data/${score_name}_${scenes[$k]}_$((score_seed + k)).mcap"
  [ -f "$f" ] || $bin/metriscope sim --scenario ${scenes[$k]} --style fatty --seed $((score_seed + k)) \
    --frames 40 --out "$f" > /dev/null
done
rm -f "$data"/*.surface.ply
$bin/metriscope train depth --supervision photometric --appearance-flow --frame-stride "$stride" \
  --lr 1e-5 --epochs "$epochs" --arch fast --width 320 --height 256 --init "$weights" \
  --pose-topic /kinematics/camera_pose --bags "$data"/unlabeled_*.mcap --out "$run"
for w in "$weights" "$run/depth.safetensors"; do
  echo "== $w"
  for k in 0 1 2 3 4 5 6 7; do
    bag="$data/${score_name}_${scenes[$k]}_$((score_seed + k)).mcap"
    $bin/mono_depth --input "$bag" --output "$data/pred.mcap" --ros-args -p weights:="$w" 2> /dev/null
    printf '%-8s seed %s: ' ${scenes[$k]} $((score_seed + k))
    .venv/bin/python scripts/depth_relief.py "$data/pred.mcap" "$bag"
  done
done

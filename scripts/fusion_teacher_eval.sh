#!/usr/bin/env bash
# Scores surfel fusion from the teacher's /metric_depth on the test scenes that
# scripts/metric_depth_eval.sh scored (README, "Surfel fusion"): for each of its eight
# scenes (seeds SEED … SEED+7) with teacher output, surfel_fusion runs offline as shipped
# on the image + that /metric_depth + the kinematics (map in the robot's base frame), then
# `metriscope eval poses` (SE(3)) and `metriscope eval cloud` (before and after a rigid ICP),
# and the final map's stable surfels (`metriscope export ply`).
#   [SCALE_SOURCE=ddso|kinematic_stereo] scripts/fusion_teacher_eval.sh STYLE SEED
# Run scripts/metric_depth_eval.sh STYLE SEED (with the same SCALE_SOURCE) first: it
# leaves the bags and the teacher's outputs in ${DATA:-/tmp/metriscope_metric_eval}.
set -euo pipefail
cd "$(dirname "$0")/.."
style=$1
seed0=$2
cargo build --locked -p metriscope -p surfel_fusion
bin=target/debug
data=${DATA:-/tmp/metriscope_metric_eval}
scenes=(abdomen folds cavity wall abdomen folds cavity wall)
source scripts/eval_steps.sh
printf '| scene, seed | poses | ATE mm | cloud RMSE mm | after rigid ICP mm | stable surfels |\n|---|---|---|---|---|---|\n'
for k in 0 1 2 3 4 5 6 7; do
  sc=${scenes[$k]}
  seed=$((seed0 + k))
  p="$data/${style}_${sc}_$seed"
  t="$p${SCALE_SOURCE:+.$SCALE_SOURCE}"
  if [ ! -f "$p.mcap" ] || [ ! -f "$t.teacher.mcap" ]; then
    echo "| $sc $seed | not run: scripts/metric_depth_eval.sh $style $seed0 first | | | | |"
    continue
  fi
  if [ "$($bin/metriscope bag info "$t.teacher.mcap" | grep -c 'Topic: /metric_depth')" -eq 0 ]; then
    echo "| $sc $seed | no teacher output | | | | |"
    continue
  fi
  cloud="$(fuse_and_score "$p" "$t" ' | ')"
  f="$t.fusion"
  echo "| $sc $seed | $(field "$f.poses.json" matched) | $(printf '%.3f' "$(field "$f.poses.json" ate_rmse_mm)") | $cloud | $(stable_surfels "$f.mcap") |"
done

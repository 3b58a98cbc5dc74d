#!/usr/bin/env bash
# The teacher and fusion on one scene with a given chain_link of ddso_scale (ADR 0027):
# the scene rendered (150 frames), the teacher graph as shipped but for chain_link
# (mono_depth → rgbd_tracker → kinematics → ddso_scale online with the offset estimated →
# metric_depth mode:=teacher), then surfel_fusion as shipped (map in the base frame), and
# one line: the teacher's metric Abs Rel and RMSE, fusion's ATE (SE(3)) and the cloud's
# RMSE before and after a rigid ICP.
#   scripts/chain_link_teacher_fusion.sh STYLE SCENARIO SEED fixed_step|recent_mean|…
# Bags go to ${DATA:-/tmp/metriscope_chain_link}.
set -euo pipefail
cd "$(dirname "$0")/.."
style=$1 sc=$2 seed=$3 link=$4
cargo build --locked -p metriscope -p mono_depth -p rgbd_tracker -p kinematics -p ddso_scale \
  -p metric_depth -p surfel_fusion
bin=target/debug
data=${DATA:-/tmp/metriscope_chain_link}
mkdir -p "$data"
source scripts/eval_steps.sh
p="$data/${style}_${sc}_$seed"
scene_bag "$p" "$style" "$sc" "$seed"
t="$p.$link"
teacher_graph "$p" "$t" -p chain_link:="$link"
$bin/metriscope eval depth "$t.teacher.mcap" "$p.mcap" --json "$t.depth.json" > /dev/null
cloud="$(fuse_and_score "$p" "$t" ' / ')"
printf '%s %s %s %s: teacher %s frames, Abs Rel %.4f, RMSE %.2f mm | fusion ATE %.3f mm | cloud %s mm\n' \
  "$style" "$sc" "$seed" "$link" "$(field "$t.depth.json" frames)" \
  "$(field "$t.depth.json" mean.abs_rel)" "$(field "$t.depth.json" mean.rmse)" \
  "$(field "$t.fusion.poses.json" ate_rmse_mm)" "$cloud"

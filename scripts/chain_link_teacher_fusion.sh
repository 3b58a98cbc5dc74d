#!/usr/bin/env bash
# The teacher and fusion on one scene with a given chain_link of ddso_scale (ADRs 0027,
# 0029): the scene rendered (150 frames), the teacher graph as shipped but for chain_link
# (mono_depth → rgbd_tracker → kinematics → ddso_scale online with the offset estimated →
# metric_depth mode:=teacher), then surfel_fusion as shipped but for depth_scale_prior
# (SIGMA, default 0, the node's default; the launch files run 0.05 in teacher mode) with
# the map in the base frame, and one line: the teacher's metric Abs Rel and RMSE, fusion's
# ATE (SE(3)), the cloud's RMSE before and after a rigid ICP, the map's F-score at 2 mm
# after the ICP and without it, and its recall at 2 mm after the ICP.
#   scripts/chain_link_teacher_fusion.sh STYLE SCENARIO SEED fixed_step|recent_mean|… [SIGMA]
# Bags go to ${DATA:-/tmp/metriscope_chain_link}: the teacher as <scene>.<link>.*, its
# fusion as <scene>.<link>.fusion.* (SIGMA 0) or <scene>.<link>_ds_<SIGMA>.fusion.*.
set -euo pipefail
cd "$(dirname "$0")/.."
style=$1 sc=$2 seed=$3 link=$4 sigma=${5:-0}
cargo build --locked -p metriscope -p mono_depth -p rgbd_tracker -p kinematics -p ddso_scale \
  -p metric_depth -p surfel_fusion 2> /dev/null
bin=target/debug
data=${DATA:-/tmp/metriscope_chain_link}
mkdir -p "$data"
source scripts/eval_steps.sh
p="$data/${style}_${sc}_$seed"
scene_bag "$p" "$style" "$sc" "$seed"
t="$p.$link"
[ -f "$t.teacher.mcap" ] || teacher_graph "$p" "$t" -p chain_link:="$link"
if ! $bin/metriscope eval depth "$t.teacher.mcap" "$p.mcap" --json "$t.depth.json" > /dev/null 2>&1; then
  echo "$style $sc $seed $link: no teacher output"
  exit 0
fi
f=$t
if [ "$sigma" != 0 ]; then
  f="${t}_ds_$sigma"
  ln -sf "$(basename "$t.teacher.mcap")" "$f.teacher.mcap"
fi
cloud="$(fuse_and_score "$p" "$f" ' / ' -p depth_scale_prior:="$sigma")"
c="$f.fusion.cloud.json"
printf '%s %s %s %s depth_scale_prior %s: teacher %s frames, Abs Rel %.4f, RMSE %.2f mm | fusion ATE %.3f mm | cloud %s mm | F 2 mm after ICP %s, unregistered %s | recall 2 mm after ICP %s\n' \
  "$style" "$sc" "$seed" "$link" "$sigma" "$(field "$t.depth.json" frames)" \
  "$(field "$t.depth.json" mean.abs_rel)" "$(field "$t.depth.json" mean.rmse)" \
  "$(field "$f.fusion.poses.json" ate_rmse_mm)" "$cloud" "$(map_score "$c" registered f_score)" \
  "$(map_score "$c" unregistered f_score)" "$(map_recall "$c")"

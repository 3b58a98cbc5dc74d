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
source scripts/eval_json.sh
p="$data/${style}_${sc}_$seed"
[ -f "$p.mcap" ] || $bin/metriscope sim --scenario "$sc" --style "$style" --seed "$seed" \
  --frames 150 --out "$p.mcap" > /dev/null
[ -f "$p.rel.mcap" ] || $bin/mono_depth --input "$p.mcap" --output "$p.rel.mcap" 2> /dev/null
[ -f "$p.trk.mcap" ] || $bin/rgbd_tracker --input "$p.mcap" --input "$p.rel.mcap" \
  --output "$p.trk.mcap" --ros-args --params-file launch_configs/rgbd_tracker.params.yaml 2> /dev/null
[ -f "$p.kin.mcap" ] || $bin/kinematics --input "$p.mcap" --output "$p.kin.mcap" 2> /dev/null
t="$p.$link"
$bin/ddso_scale --input "$p.mcap" --input "$p.kin.mcap" --input "$p.trk.mcap" --input "$p.rel.mcap" \
  --output "$t.scale.mcap" --ros-args --params-file launch_configs/ddso_scale.params.yaml \
  -p estimate_time_offset:=true -p chain_link:="$link" 2> /dev/null
$bin/metric_depth --input "$p.rel.mcap" --input "$t.scale.mcap" --output "$t.teacher.mcap" \
  --ros-args -p mode:=teacher 2> /dev/null
$bin/metriscope eval depth "$t.teacher.mcap" "$p.mcap" --json "$t.depth.json" > /dev/null
$bin/surfel_fusion --input "$p.mcap" --input "$t.teacher.mcap" --input "$p.kin.mcap" \
  --output "$t.fusion.mcap" --ros-args --params-file launch_configs/surfel_fusion.params.yaml \
  -p map_origin:=kinematics 2> /dev/null
$bin/metriscope eval poses "$t.fusion.mcap" "$p.mcap" --pred-topic /fusion/pose --align se3 \
  --json "$t.poses.json" > /dev/null
if $bin/metriscope eval cloud "$t.fusion.mcap" "$p.surface.ply" --json "$t.cloud.json" > /dev/null 2>&1; then
  cloud="$(printf '%.3f / %.3f' "$(field "$t.cloud.json" unregistered_rmse_mm)" \
    "$(field "$t.cloud.json" registered_rmse_mm)")"
else
  cloud="no stable surfels"
fi
printf '%s %s %s %s: teacher %s frames, Abs Rel %.4f, RMSE %.2f mm | fusion ATE %.3f mm | cloud %s mm\n' \
  "$style" "$sc" "$seed" "$link" "$(field "$t.depth.json" frames)" \
  "$(field "$t.depth.json" mean.abs_rel)" "$(field "$t.depth.json" mean.rmse)" \
  "$(field "$t.poses.json" ate_rmse_mm)" "$cloud"

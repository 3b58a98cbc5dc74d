#!/usr/bin/env bash
# Surfel fusion from the teacher's /metric_depth with and without the per-frame depth
# scale (`depth_scale_prior`, README "Surfel fusion"): on one scene, the teacher graph as
# shipped (scripts/eval_steps.sh teacher_graph; kept between runs), then surfel_fusion as
# shipped but for depth_scale_prior, once per SIGMA (0 = off), one line each: fusion's ATE
# (SE(3)), the cloud's RMSE before and after a rigid ICP, the final map's stable surfels
# and its recall (the share of the seen true surface within 2 mm of it, after the ICP).
#   [SOURCE=student] scripts/fusion_depth_scale.sh STYLE SCENARIO SEED SIGMA…
# Bags go to ${DATA:-/tmp/metriscope_depth_scale} as <style>_<scenario>_<seed>.*; the
# layout is scripts/metric_depth_eval.sh's, so DATA=/tmp/metriscope_metric_eval scores
# its test scenes.
set -euo pipefail
cd "$(dirname "$0")/.."
style=$1 sc=$2 seed=$3
shift 3
cargo build --locked -p metriscope -p mono_depth -p rgbd_tracker -p kinematics -p ddso_scale \
  -p metric_depth -p surfel_fusion 2> /dev/null
bin=target/debug
data=${DATA:-/tmp/metriscope_depth_scale}
mkdir -p "$data"
source scripts/eval_steps.sh
p="$data/${style}_${sc}_$seed"
scene_bag "$p" "$style" "$sc" "$seed"
# SOURCE=student fuses the student's /metric_depth (metric_depth as shipped) instead of
# the teacher's; its runs are named <scene>.student_depth_scale_<σ>.*.
source_=${SOURCE:-teacher}
if [ "$source_" = student ]; then
  [ -f "$p.kin.mcap" ] || $bin/kinematics --input "$p.mcap" --output "$p.kin.mcap" 2> /dev/null
  [ -f "$p.student.mcap" ] || $bin/metric_depth --input "$p.mcap" --output "$p.student.mcap" \
    --ros-args -p weights:=weights/metric_depth_sim.safetensors 2> /dev/null
  depth="$p.student.mcap" name="$p.student_depth_scale"
else
  [ -f "$p.teacher.mcap" ] || teacher_graph "$p" "$p"
  depth="$p.teacher.mcap" name="$p.depth_scale"
fi
if [ "$($bin/metriscope bag info "$depth" | grep -c 'Topic: /metric_depth')" -eq 0 ]; then
  echo "$style $sc $seed: no $source_ output"
  exit 0
fi
for sigma in "$@"; do
  t="${name}_$sigma"
  ln -sf "$(basename "$depth")" "$t.teacher.mcap"
  cloud="$(fuse_and_score "$p" "$t" ' / ' -p depth_scale_prior:="$sigma")"
  printf '%s %s %s %s depth_scale_prior %s: ATE %.3f mm | cloud %s mm | %s stable surfels | recall 2 mm %s\n' \
    "$style" "$sc" "$seed" "$source_" "$sigma" "$(field "$t.fusion.poses.json" ate_rmse_mm)" "$cloud" \
    "$(stable_surfels "$t.fusion.mcap")" "$(map_recall "$t.fusion.cloud.json")"
done

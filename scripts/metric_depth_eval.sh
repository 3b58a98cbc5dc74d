#!/usr/bin/env bash
# Scores /metric_depth in both modes on test scenes (README, "Metric depth"), metric (no
# median scaling): for each of the four scenes twice (seeds SEED … SEED+7, 150 frames,
# the simulator's real-arm kinematic error) the nodes run offline as shipped —
#   student: metric_depth (mode: student) on the images;
#   teacher: mono_depth → rgbd_tracker → kinematics → ddso_scale (online, time offset
#            estimated; the params file's scale_source, or SCALE_SOURCE) → metric_depth
#            (mode: teacher);
# then `metriscope eval depth` per mode. The teacher has no output until ddso_scale's
# first valid scale, so its frames are fewer.
#   [SCALE_SOURCE=ddso|kinematic_stereo] scripts/metric_depth_eval.sh STYLE SEED [STUDENT_WEIGHTS]
# Bags go to ${DATA:-/tmp/metriscope_metric_eval}; the teacher's outputs are kept there
# between runs (they do not depend on the student). Without the student's weights only
# the teacher is scored.
set -euo pipefail
cd "$(dirname "$0")/.."
style=$1
seed0=$2
student=${3:-weights/metric_depth_sim.safetensors}
cargo build --locked -p metriscope -p mono_depth -p rgbd_tracker -p kinematics -p ddso_scale \
  -p metric_depth
bin=target/debug
data=${DATA:-/tmp/metriscope_metric_eval}
mkdir -p "$data"
scenes=(abdomen folds cavity wall abdomen folds cavity wall)
source scripts/eval_steps.sh
printf '| scene, seed | student: frames, Abs Rel, RMSE mm, δ<1.25 | teacher: frames, Abs Rel, RMSE mm, δ<1.25 |\n|---|---|---|\n'
for k in 0 1 2 3 4 5 6 7; do
  sc=${scenes[$k]}
  seed=$((seed0 + k))
  bag="$data/${style}_${sc}_$seed.mcap"
  [ -f "$bag" ] || $bin/metriscope sim --scenario $sc --style $style --seed $seed --frames 150 \
    --out "$bag" > /dev/null
  p="$data/${style}_${sc}_$seed"
  rm -f "$p.student.mcap"
  if [ -f "$student" ]; then
    $bin/metric_depth --input "$bag" --output "$p.student.mcap" \
      --ros-args -p weights:="$student" 2> /dev/null
  fi
  # The teacher's chain does not depend on the student: kept between runs (per
  # SCALE_SOURCE; the relative depth, tracking and kinematics are shared).
  t="$p${SCALE_SOURCE:+.$SCALE_SOURCE}"
  if [ ! -f "$t.teacher.mcap" ]; then
    teacher_graph "$p" "$t" ${SCALE_SOURCE:+-p scale_source:=$SCALE_SOURCE}
  fi
  row="| $sc $seed"
  for mode in student teacher; do
    q=$p; [ $mode = student ] || q=$t
    if $bin/metriscope eval depth "$q.$mode.mcap" "$bag" --json "$q.$mode.json" > /dev/null 2>&1; then
      j="$q.$mode.json"
      row="$row | $(field "$j" frames), $(printf '%.4f, %.2f, %.3f' "$(field "$j" mean.abs_rel)" \
        "$(field "$j" mean.rmse)" "$(field "$j" mean.a1)")"
    else
      row="$row | no output"
    fi
  done
  echo "$row |"
done

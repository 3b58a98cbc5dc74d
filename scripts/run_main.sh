#!/usr/bin/env bash
# The main job (README). With the nodes that exist so far it runs the kinematics node over
# the shipped simulated bag (joint states -> camera poses), scores those poses against the
# simulator's ground truth, scores the ground-truth depth through the evaluation tool as a
# sanity line, and replays a bag over DDS (localhost only) while recording it, comparing
# what came back. Outputs go to out/main/. Later issues add the perception nodes here.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked -p metriscope -p kinematics
bin=target/debug
bag=bags/sim_abdomen_s11.mcap
mkdir -p out/main
rm -rf out/main/replayed.mcap out/main/kinematics.mcap

echo "== shipped bag"
$bin/metriscope bag info $bag

echo "== kinematics node, offline: /joint_states -> /tf, /tf_static, /kinematics/camera_pose"
$bin/kinematics --input $bag --output out/main/kinematics.mcap
$bin/metriscope bag info out/main/kinematics.mcap

echo "== kinematic camera poses vs ground truth (encoder noise + 10 ms joint latency)"
$bin/metriscope eval poses out/main/kinematics.mcap $bag --pred-topic /kinematics/camera_pose \
  --align se3 --json out/main/kinematics_poses.json --plot out/main/kinematics_poses.png

echo "== evaluation sanity: ground-truth depth scored against itself"
$bin/metriscope eval depth $bag $bag --pred-topic /ground_truth/depth --json out/main/gt_depth.json

echo "== replay bags/samples.mcap over DDS and record it"
ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-17} scripts/in_private_net.sh bash -c '
  bin=$1
  $bin bag record --all -o out/main/replayed.mcap > out/main/record.log 2>&1 &
  rec=$!
  # The delay lets the recorder discover the player and match its topics.
  $bin bag play bags/samples.mcap --delay 3
  sleep 1
  kill -INT $rec
  wait $rec
  cat out/main/record.log' bash "$bin/metriscope"

echo "== delivery per topic (recorded / in the shipped bag)"
paste <($bin/metriscope bag info bags/samples.mcap | grep -o 'Topic: [^ ]* *| Type: [^ ]* | Count: [0-9]*' | awk '{print $2, $NF}' | sort) \
      <($bin/metriscope bag info out/main/replayed.mcap | grep -o 'Topic: [^ ]* *| Type: [^ ]* | Count: [0-9]*' | awk '{print $2, $NF}' | sort) |
  awk '{ printf "%-28s %4s / %-4s\n", $1, ($3 == $1 ? $4 : 0), $2 }'

#!/usr/bin/env bash
# The main job (README). With the nodes that exist so far it runs the kinematics node over
# the shipped simulated bag (joint states -> camera poses) and scores those poses against
# the simulator's ground truth, runs the mono_depth node (shipped weights) over both
# shipped bags and scores its relative depth (median-scaled), tracks the camera on that
# depth (rgbd_tracker, Sim(3) ATE), estimates the metric scale from the kinematics
# (ddso_scale, offline), and replays a bag over DDS (localhost only) while recording it,
# comparing what came back. Outputs go to out/main/. Later issues add metric depth and
# fusion here.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked -p metriscope -p kinematics -p mono_depth -p rgbd_tracker -p ddso_scale
bin=target/debug
bag=bags/sim_abdomen_s11.mcap
mkdir -p out/main
rm -rf out/main/replayed.mcap out/main/kinematics.mcap out/main/mono_depth_*.mcap \
  out/main/tracker.mcap out/main/scale.mcap

echo "== shipped bag"
$bin/metriscope bag info $bag

echo "== kinematics node, offline: /joint_states -> /tf, /tf_static, /kinematics/camera_pose"
$bin/kinematics --input $bag --output out/main/kinematics.mcap
$bin/metriscope bag info out/main/kinematics.mcap

echo "== kinematic camera poses vs ground truth (encoder noise + 10 ms joint latency)"
$bin/metriscope eval poses out/main/kinematics.mcap $bag --pred-topic /kinematics/camera_pose \
  --align se3 --json out/main/kinematics_poses.json --plot out/main/kinematics_poses.png

echo "== mono_depth node, offline: /camera/image_raw -> /depth/relative (weights/mono_depth_sim.safetensors)"
for b in bags/sim_abdomen_s11.mcap bags/sim_folds_s22.mcap; do
  name=$(basename "$b" .mcap)
  time $bin/mono_depth --input "$b" --output "out/main/mono_depth_$name.mcap"
  echo "-- $name: relative depth vs ground truth, median-scaled (a seed the weights were not trained on)"
  $bin/metriscope eval depth "out/main/mono_depth_$name.mcap" "$b" --pred-topic /depth/relative \
    --median-scaling --json "out/main/mono_depth_$name.json"
done

echo "== rgbd_tracker, offline: image + /depth/relative (mono_depth) -> /tracker/pose"
$bin/rgbd_tracker --input $bag --input out/main/mono_depth_sim_abdomen_s11.mcap --output out/main/tracker.mcap \
  --ros-args --params-file launch_configs/rgbd_tracker.params.yaml
$bin/metriscope eval poses out/main/tracker.mcap $bag --pred-topic /tracker/pose --align sim3 \
  --json out/main/tracker_poses.json

echo "== ddso_scale, offline: /kinematics/camera_pose + /tracker/pose -> /scale (centred window)"
$bin/ddso_scale --input out/main/kinematics.mcap --input out/main/tracker.mcap --output out/main/scale.mcap \
  --ros-args --params-file launch_configs/ddso_scale.params.yaml -p mode:=offline -p min_pairs:=8
$bin/metriscope bag info out/main/scale.mcap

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

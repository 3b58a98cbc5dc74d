#!/usr/bin/env bash
# The main job (README). With the nodes that exist so far it runs the kinematics node over
# the shipped simulated bag (joint states -> camera poses) and scores those poses against
# the simulator's ground truth, runs the mono_depth node (shipped weights) over both
# shipped bags and scores its relative depth (median-scaled), tracks the camera on that
# depth (rgbd_tracker, Sim(3) ATE), estimates the metric scale from the kinematics
# (ddso_scale, offline), scores /metric_depth in both modes of metric_depth (the student,
# and the teacher riding on the chain's online scale) on a rendered 300-frame sequence,
# fuses that sequence's image + /metric_depth + kinematics into surfels (surfel_fusion,
# both modes; poses and reconstruction scored), runs the whole graph live on that sequence
# with metriscope launch (every output recorded and scored in one table with each node's
# rate, latency and CPU; a rerun recording saved by the viz node), and replays a bag over
# DDS (localhost only) while recording it, comparing what came back. Outputs go to
# out/main/ (the graph's: graph.mcap, graph.ply, graph.rrd, graph.json).
set -euo pipefail
cd "$(dirname "$0")/.."
# The test command's build (every node binary is built for its package's tests), so that
# the main job and the tests share one build: a `cargo build -p …` of the nodes alone
# leaves the dev-dependencies' features out and would rebuild the crates whose features
# differ.
cargo test --workspace --locked --no-run 2>&1 | grep -v '^ *Executable '
bin=target/debug
bag=bags/sim_abdomen_s11.mcap
mkdir -p out/main
rm -rf out/main/sim_abdomen_s71.mcap out/main/replayed.mcap out/main/kinematics.mcap out/main/mono_depth_*.mcap \
  out/main/tracker.mcap out/main/scale.mcap out/main/metric_*.mcap out/main/fusion_*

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

echo "== ddso_scale, offline: image + camera_info + /depth/relative + /kinematics/camera_pose (+ /tracker/pose for the time offset) -> /scale (kinematic stereo, each frame's own)"
$bin/ddso_scale --input $bag --input out/main/kinematics.mcap --input out/main/tracker.mcap \
  --input out/main/mono_depth_sim_abdomen_s11.mcap --output out/main/scale.mcap \
  --ros-args --params-file launch_configs/ddso_scale.params.yaml -p mode:=offline -p min_pairs:=8
$bin/metriscope bag info out/main/scale.mcap

# The shipped bags (32 frames) are shorter than ddso_scale's warm-up, so metric depth runs
# on a rendered sequence (deterministic: the same bytes every time).
seq=out/main/sim_abdomen_s71.mcap
echo "== metric_depth on $seq (300 frames rendered by metriscope sim; seed 71 tuned the chain, the student never saw it)"
[ -f $seq ] || $bin/metriscope sim --scenario abdomen --seed 71 --frames 300 --out $seq > /dev/null
m=out/main/metric
$bin/metric_depth --input $seq --output ${m}_student.mcap \
  --ros-args --params-file launch_configs/metric_depth.params.yaml
$bin/mono_depth --input $seq --output ${m}_relative.mcap
$bin/rgbd_tracker --input $seq --input ${m}_relative.mcap --output ${m}_tracker.mcap \
  --ros-args --params-file launch_configs/rgbd_tracker.params.yaml
$bin/kinematics --input $seq --output ${m}_kinematics.mcap
$bin/ddso_scale --input $seq --input ${m}_kinematics.mcap --input ${m}_tracker.mcap --input ${m}_relative.mcap \
  --output ${m}_scale.mcap \
  --ros-args --params-file launch_configs/ddso_scale.params.yaml -p estimate_time_offset:=true
$bin/metric_depth --input ${m}_relative.mcap --input ${m}_scale.mcap --output ${m}_teacher.mcap \
  --ros-args --params-file launch_configs/metric_depth.params.yaml -p mode:=teacher
for mode in student teacher; do
  echo "-- /metric_depth, mode: $mode, against the ground truth (metric: no median scaling)"
  if [ "$($bin/metriscope bag info ${m}_$mode.mcap | grep -c 'Topic: /metric_depth')" -eq 0 ]; then
    echo "no /metric_depth: ddso_scale's online scale never became valid on this sequence"
    continue
  fi
  $bin/metriscope eval depth ${m}_$mode.mcap $seq --json ${m}_$mode.json
done

echo "== surfel_fusion on $seq: image + /metric_depth + /kinematics/camera_pose -> /surfel_cloud, /fusion/pose"
# The map in the robot's base frame (map_origin: kinematics), so that the cloud is scored
# against the true surface without registration too (then after a rigid ICP).
for mode in student teacher; do
  if [ "$($bin/metriscope bag info ${m}_$mode.mcap | grep -c 'Topic: /metric_depth')" -eq 0 ]; then
    continue
  fi
  f=out/main/fusion_$mode
  # As the launch files do: each frame's depth unit solved for on the teacher's depth.
  scale_prior=0.0
  [ $mode = teacher ] && scale_prior=0.05
  $bin/surfel_fusion --input $seq --input ${m}_$mode.mcap --input ${m}_kinematics.mcap --output $f.mcap \
    --ros-args --params-file launch_configs/surfel_fusion.params.yaml -p map_origin:=kinematics \
    -p ply_path:=$f.ply -p depth_scale_prior:=$scale_prior
  echo "-- fusion from /metric_depth ($mode): /fusion/pose against the truth (SE(3))"
  $bin/metriscope eval poses $f.mcap $seq --pred-topic /fusion/pose --align se3 --json ${f}_poses.json
  echo "-- fusion from /metric_depth ($mode): the final /surfel_cloud against the true surface"
  $bin/metriscope eval cloud $f.mcap ${seq%.mcap}.surface.ply --seen $seq --json ${f}_cloud.json
done

echo "== the whole graph live over DDS: metriscope launch launch_configs/replay.launch.yaml on $seq"
# Every node its own process, DDS on loopback only (a private network namespace), the
# sequence played at a tenth of real time (2.5 frames a second, so that every node keeps
# up on two cores; scripts/bench_graph.sh plays it faster) with /clock; the contract
# outputs recorded, the final map written as PLY, a rerun recording (every 5th image) by
# the viz node. The launch ends by itself once the bag has played and the nodes flushed.
g=out/main/graph
rm -rf $g.mcap $g.ply $g.rrd $g.json ${g}_launch.json out/main/graph_log
ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-17} scripts/in_private_net.sh \
  $bin/metriscope launch launch_configs/replay.launch.yaml bag:=$seq record:=$g.mcap ply:=$g.ply \
  rrd:=$g.rrd rrd_image_every:=5 rate:=0.1 --log-dir out/main/graph_log --report ${g}_launch.json \
  > out/main/graph_launch.log 2>&1 || { tail -40 out/main/graph_launch.log; exit 1; }
grep -E '\[launch\]|done \(|^\|' out/main/graph_launch.log
$bin/metriscope bag info $g.mcap
ls -l $g.rrd
echo "-- graph: one table (each node's rate, latency and CPU; depth, scale, poses and the map against the truth)"
$bin/metriscope eval graph $g.mcap --truth $seq --surface ${seq%.mcap}.surface.ply \
  --launch-report ${g}_launch.json --json $g.json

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

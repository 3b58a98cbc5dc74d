#!/usr/bin/env bash
# End-to-end speed of the whole graph (README, "End-to-end speed"): the replay launch over a
# rendered 300-frame 320x256 sequence at several playback rates (1.0 = the sequence's 25 fps),
# every node its own process over DDS on loopback, the outputs recorded; then per node the
# frames it kept up with, its output rate, its latency from the input frame (p50/p95) and its
# CPU, from `metriscope eval graph`. Not part of the test command (minutes, and timings need
# a quiet machine).
#   scripts/bench_graph.sh [RATE ...]        (default: 1.0 0.5 0.25)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked -p metriscope -p kinematics -p mono_depth -p rgbd_tracker -p ddso_scale \
  -p metric_depth -p surfel_fusion -p viz
bin=target/debug
out=out/bench_graph
mkdir -p $out
seq=out/main/sim_abdomen_s71.mcap
mkdir -p out/main
[ -f $seq ] || $bin/metriscope sim --scenario abdomen --seed 71 --frames 300 --out $seq > /dev/null
rates=("$@")
[ ${#rates[@]} -gt 0 ] || rates=(1.0 0.5 0.25)
for rate in "${rates[@]}"; do
  r=$out/rate_$rate
  rm -rf $r.mcap ${r}_launch.json $r.json ${r}_log
  echo "== rate $rate ($(awk "BEGIN { print 25 * $rate }") frames/s in; the sequence is 25 fps)"
  ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-18} scripts/in_private_net.sh \
    $bin/metriscope launch launch_configs/replay.launch.yaml bag:=$seq record:=$r.mcap \
    rate:=$rate log_output:=log --log-dir ${r}_log --report ${r}_launch.json \
    > ${r}_launch.txt 2>&1 || { tail -30 ${r}_launch.txt; exit 1; }
  grep -E '^\|' ${r}_launch.txt
  $bin/metriscope eval graph $r.mcap --launch-report ${r}_launch.json --json $r.json
done

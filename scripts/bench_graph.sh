#!/usr/bin/env bash
# End-to-end speed of the whole graph (README, "End-to-end speed"): the replay launch over a
# rendered 300-frame 320x256 sequence at several playback rates (1.0 = the sequence's 25 fps),
# every node its own process over DDS on loopback, the outputs recorded; then per node the
# frames it kept up with, its output rate, its latency from the input frame (p50/p95) and its
# CPU, from `metriscope eval graph`. Not part of the test command (minutes, and timings need
# a quiet machine).
#   scripts/bench_graph.sh [RATE ...]        (default: 1.0 0.5 0.25)
#   ALONE=mono_depth scripts/bench_graph.sh 1.0   (that node alone: player, node, recorder)
#   SIZE=1280x1024 scripts/bench_graph.sh 1.0     (endoscope-size frames: the networks resize
#                                                  to their input, tracker and fusion bin by 4)
#   METRIC_MODE=teacher scripts/bench_graph.sh 1.0 (metric_depth scales /depth/relative: one
#                                                  network in the graph instead of two)
#   Other launch arguments pass through LAUNCH_ARGS, e.g. LAUNCH_ARGS="network_threads:=0".
#   (set -u and an empty array: bash ≥ 4.4.)
set -euo pipefail
cd "$(dirname "$0")/.."
# The test command's build (every node binary is built for its package's tests): a
# `cargo build -p …` of the nodes alone leaves the dev-dependencies' features out, so it would
# rebuild the crates whose features differ.
cargo test --workspace --locked --no-run 2>&1 | grep -v '^ *Executable '
bin=target/debug
out=out/bench_graph
mkdir -p $out out/main
size=${SIZE:-320x256}
width=${size%x*}
height=${size#*x}
binning=$(( width / 320 ))
[ $binning -ge 1 ] || binning=1
if [ "$size" = 320x256 ]; then
  seq=out/main/sim_abdomen_s71.mcap
else
  seq=out/main/sim_abdomen_s71_$size.mcap
  out=$out/$size
  mkdir -p $out
fi
[ -f $seq ] || $bin/metriscope sim --scenario abdomen --seed 71 --frames 300 \
  --width $width --height $height --out $seq > /dev/null
mode=${METRIC_MODE:-student}
# LAUNCH_ARGS is read with the shell's quoting: LAUNCH_ARGS="fusion_prefix:='nice -n 5'".
eval "extra=(${LAUNCH_ARGS:-})"
if [ "$mode" = teacher ]; then
  out=$out/teacher
  mkdir -p $out
fi
rates=("$@")
[ ${#rates[@]} -gt 0 ] || rates=(1.0 0.5 0.25)
for rate in "${rates[@]}"; do
  r=$out/rate_$rate
  echo "== rate $rate ($(awk "BEGIN { print 25 * $rate }") frames/s in; the sequence is 25 fps)"
  launch_file=launch_configs/replay.launch.yaml
  if [ -n "${ALONE:-}" ]; then
    # One network node between the player and the recorder: its cost without the others.
    [ "$ALONE" = mono_depth ] || [ "$ALONE" = metric_depth ] \
      || { echo "ALONE must be mono_depth or metric_depth" >&2; exit 2; }
    r=$out/alone_${ALONE}_rate_$rate
    launch_file=$out/alone_$ALONE.launch.yaml
    cat > $launch_file <<YAML
launch:
- arg: {name: bag}
- arg: {name: record}
- arg: {name: rate}
- arg: {name: log_output, default: log}
- arg: {name: input_binning, default: "1"}
- arg: {name: metric_mode, default: student}
- arg: {name: network_threads, default: "1"}
- executable:
    name: player
    cmd: metriscope bag play \$(var bag) --clock --rate \$(var rate) --delay 3 --linger 3 --topics /camera/image_raw /camera/camera_info /joint_states
    on_exit: shutdown
- node:
    pkg: metriscope
    exec: $ALONE
    name: $ALONE
    output: \$(var log_output)
    env:
    - {name: RAYON_NUM_THREADS, value: \$(var network_threads)}
    param:
    - from: \$(find-pkg-share metriscope)/launch_configs/$ALONE.params.yaml
    - {name: use_sim_time, value: true}
- executable:
    name: recorder
    cmd: metriscope bag record -o \$(var record) /camera/camera_info /depth/relative /metric_depth
YAML
  fi
  rm -rf $r.mcap ${r}_launch.json $r.json ${r}_log
  ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-18} scripts/in_private_net.sh \
    $bin/metriscope launch $launch_file bag:=$seq record:=$r.mcap \
    rate:=$rate input_binning:=$binning metric_mode:=$mode "${extra[@]}" log_output:=log --log-dir ${r}_log --report ${r}_launch.json \
    > ${r}_launch.txt 2>&1 || { tail -30 ${r}_launch.txt; exit 1; }
  grep -E '^\|' ${r}_launch.txt
  $bin/metriscope eval graph $r.mcap --launch-report ${r}_launch.json --json $r.json
done

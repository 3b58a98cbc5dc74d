#!/usr/bin/env bash
# The main job (README). Until the perception nodes exist (later issues), it exercises the
# whole transport: lists the shipped bag, plays it over DDS (localhost only) while
# `metriscope bag record` captures everything, and compares what came back with what was
# sent. Outputs go to out/main/.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked -p metriscope
bin=target/debug/metriscope
mkdir -p out/main
rm -rf out/main/replayed.mcap

echo "== shipped bag"
$bin bag info bags/samples.mcap

echo "== replay over DDS and record it"
ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-17} scripts/in_private_net.sh bash -c '
  bin=$1
  $bin bag record --all -o out/main/replayed.mcap > out/main/record.log 2>&1 &
  rec=$!
  # The delay lets the recorder discover the player and match its topics.
  $bin bag play bags/samples.mcap --delay 3
  sleep 1
  kill -INT $rec
  wait $rec
  cat out/main/record.log' bash "$bin"

echo "== recorded bag"
$bin bag info out/main/replayed.mcap

echo "== delivery per topic (recorded / in the shipped bag)"
paste <($bin bag info bags/samples.mcap | grep -o 'Topic: [^ ]* *| Type: [^ ]* | Count: [0-9]*' | awk '{print $2, $NF}' | sort) \
      <($bin bag info out/main/replayed.mcap | grep -o 'Topic: [^ ]* *| Type: [^ ]* | Count: [0-9]*' | awk '{print $2, $NF}' | sort) |
  awk '{ printf "%-28s %4s / %-4s\n", $1, ($3 == $1 ? $4 : 0), $2 }'

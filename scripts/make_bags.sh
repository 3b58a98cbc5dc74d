#!/usr/bin/env bash
# Regenerates the shipped simulated bags in bags/ (deterministic per seed):
#   sim_abdomen_s11.mcap, sim_folds_s22.mcap (320x256, 25 fps, 32 frames, zstd 19)
# and their true surfaces (*.surface.ply, base_link frame, metres).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked -p metriscope
bin=target/debug/metriscope
$bin sim --scenario abdomen --seed 11 --frames 32 --kinematic-error encoder --compression-level 19 --out bags/sim_abdomen_s11.mcap --preview docs/images/sim_abdomen_s11.png
$bin sim --scenario folds --seed 22 --frames 32 --kinematic-error encoder --compression-level 19 --out bags/sim_folds_s22.mcap --preview docs/images/sim_folds_s22.png
ls -l bags/

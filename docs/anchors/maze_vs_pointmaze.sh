#!/usr/bin/env bash
# Maze2D (ours) beside PointMaze_Large-v3 (Gymnasium-Robotics on MuJoCo), in one run.
# Usage: docs/anchors/maze_vs_pointmaze.sh PYTHON   (a python with gymnasium-robotics + mujoco)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${1:-python3}
cargo build --release -q -p mpg-cli
MPG=target/release/mpg
$PY docs/anchors/pointmaze_bench.py 100000 2>/dev/null
$MPG bench env MPG-Maze2D-v0 --steps 20000000 --json
$MPG bench env MPG-Maze2D-v0 --vec 1024 --threads 1 --steps 20000000 --json
$MPG bench env MPG-Maze2D-v0 --vec 1024 --threads 2 --steps 20000000 --json
$PY docs/anchors/pointmaze_bench.py 100000 2>/dev/null
/usr/bin/time -v $MPG bench env MPG-Maze2D-v0 --vec 1024 --steps 5000000 --json 2>&1 | grep -E 'steps_per_sec|Maximum resident'

#!/usr/bin/env bash
# Are the odometry edges' information matrices honest? For each preset and sensor, a seeded
# simulated run goes through `tether odometry` and the NEES of its keyframe edges against the
# ground truth is printed as one JSON line (calibrated: mean near the degrees of freedom).
# Usage: bench/odometry_consistency.sh [BUILD_DIR] [SCANS] [SEED]
set -euo pipefail
build_dir=${1:-build}
scans=${2:-400}
seed=${3:-11}
tether="$build_dir/cli/tether"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for preset in office warehouse corridor; do
  for lidar in 2d 3d; do
    rm -rf "$work/run"
    "$tether" simulate --preset "$preset" --seed "$seed" --lidar "$lidar" --max-scans "$scans" \
      -o "$work/run" >/dev/null
    "$tether" odometry "$work/run/robot_0" --out "$work/est.tum" --report "$work/report.json" \
      >/dev/null
    printf '{"bench":"odometry_consistency","preset":"%s","lidar":"%s","seed":%d,"report":%s}\n' \
      "$preset" "$lidar" "$seed" "$(tr -d '\n ' <"$work/report.json")"
  done
done

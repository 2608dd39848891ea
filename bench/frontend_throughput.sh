#!/usr/bin/env bash
# End-to-end frontend throughput: tether-server and tether-frontend on loopback, ROBOTS robots
# of a simulated office (64-ring LiDAR, ~64k points per scan) replayed in parallel, unpaced,
# each through its own `tether replay` stream. Prints one JSON line per robot and a total line.
# Usage: bench/frontend_throughput.sh [BUILD_DIR] [SCANS_PER_ROBOT] [ROBOTS] [BEAMS]
#                                    [FRONTEND_FLAG...]   e.g. --no-place-recognition
set -euo pipefail
build_dir=${1:-build}
scans=${2:-200}
robots=${3:-2}
beams=${4:-64}
shift $(($# < 4 ? $# : 4))
frontend_flags=("$@")
tether="$build_dir/cli/tether"
work=$(mktemp -d)
source "$(dirname "$0")/../scripts/lib/services.sh"
trap 'stop_services; rm -rf "$work"' EXIT

"$tether" simulate --preset office --seed 1 --robots "$robots" --lidar 3d --beams "$beams" \
  --max-scans "$scans" -o "$work/run" >/dev/null
start_server_and_frontend "$work" "$build_dir" "$work/server" "$work/frontend" "${frontend_flags[@]}"
frontend=$FRONTEND_ADDRESS

start=$(date +%s.%N)
replays=()
for ((r = 0; r < robots; ++r)); do
  "$tether" replay "$work/run/robot_$r" --frontend "$frontend" --map bench --no-optimize \
    --report "$work/robot_$r.json" >/dev/null 2>&1 &
  replays+=($!)
done
for pid in "${replays[@]}"; do wait "$pid"; done
end=$(date +%s.%N)

total=0
for ((r = 0; r < robots; ++r)); do
  report=$(tr -d '\n ' <"$work/robot_$r.json")
  printf '{"bench":"frontend_throughput","robot":%d,"beams":%d,"report":%s}\n' "$r" "$beams" "$report"
  total=$((total + $(sed -n 's/.*"scans":\([0-9]*\).*/\1/p' <<<"$report")))
done
awk -v s="$start" -v e="$end" -v n="$total" -v r="$robots" -v b="$beams" 'BEGIN {
  printf "{\"bench\":\"frontend_throughput\",\"robots\":%d,\"beams\":%d,\"scans\":%d,\"wall_seconds\":%.3f,\"scans_per_second\":%.1f}\n", r, b, n, e - s, n / (e - s) }'

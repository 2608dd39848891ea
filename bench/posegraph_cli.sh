#!/usr/bin/env bash
# Whole-process timing of `tether optimize` (read, initialise, solve, write the result) on every
# .g2o file of a folder: one JSON line per file with the median wall time of N runs.
# Usage: bench/posegraph_cli.sh [BUILD_DIR] [DATA_DIR] [RUNS]
set -euo pipefail
build_dir=${1:-build}
data_dir=${2:-../shared/data/posegraph}
runs=${3:-3}
tether="$build_dir/cli/tether"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for file in "$data_dir"/*.g2o; do
  name=$(basename "$file" .g2o)
  times=()
  for _ in $(seq 1 "$runs"); do
    # Bash's own clock: a `date` process would add its start-up (~1 ms) to every run.
    start=$EPOCHREALTIME
    # Files with non-positive-definite information (cubicle) are repaired; the report says so.
    "$tether" optimize "$file" -o "$work/out.g2o" --report "$work/report.json" \
      --repair-information >/dev/null
    end=$EPOCHREALTIME
    times+=("$(awk -v a="$start" -v b="$end" 'BEGIN { printf "%.6f", b - a }')")
  done
  median=$(printf '%s\n' "${times[@]}" | sort -g | sed -n "$(( (runs + 1) / 2 ))p")
  report=$(tr -d '\n ' <"$work/report.json")
  printf '{"bench":"posegraph_cli","dataset":"%s","runs":%d,"wall_seconds_median":%.4f,"report":%s}\n' \
    "$name" "$runs" "$median" "$report"
done

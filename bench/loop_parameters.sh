#!/usr/bin/env bash
# The seed design's loop-closure parameter study: candidate and accepted loop counts, and the
# accuracy they lead to, over a grid of S (sample every S-th keyframe), E (largest distance
# between the estimates, m) and O (smallest estimated view overlap; 0 = no filter), on a
# simulated 2D office run (ATE against its ground truth) and on the ACES log (mean relation
# error against aces.relations, when ../shared/data is there). One JSON line per setting.
# Usage: bench/loop_parameters.sh [BUILD_DIR] [DATA_DIR] ["S values"] ["E values"] ["O values"]
#                                 ["datasets": sim and/or aces]
set -euo pipefail
build_dir=${1:-build}
data_dir=${2:-../shared/data}
s_values=${3:-"1 2 3 4"}
e_values=${4:-"1 2 3 4 5"}
o_values=${5:-"0 0.45 0.5 0.55"}
wanted=${6:-"sim aces"}
tether="$build_dir/cli/tether"
work=$(mktemp -d)
source "$(dirname "$0")/../scripts/lib/services.sh"
trap 'stop_services; rm -rf "$work"' EXIT

datasets=()
if [[ " $wanted " == *" sim "* ]]; then
  "$tether" simulate --preset office --seed 3 --lidar 2d -o "$work/sim" >/dev/null
  datasets+=("sim:$work/sim/robot_0")
fi
if [[ " $wanted " == *" aces "* ]]; then
  if [[ -f "$data_dir/laser2d/aces.clf.bz2" ]]; then
    datasets+=("aces:$data_dir/laser2d/aces.clf.bz2")
  else
    echo "loop_parameters: $data_dir/laser2d/aces.clf.bz2 is absent: the ACES rows are skipped" >&2
  fi
fi

run=0
for dataset in "${datasets[@]}"; do
  name=${dataset%%:*}
  input=${dataset#*:}
  for S in $s_values; do
    for E in $e_values; do
      for O in $o_values; do
        run=$((run + 1))
        dir="$work/run$run"
        mkdir -p "$dir"
        start_server_and_frontend "$dir" "$build_dir" "$dir/server" "$dir/frontend" \
          --loop-sample "$S" --loop-distance "$E" --loop-overlap "$O"
        frontend=$FRONTEND_ADDRESS
        if ! "$tether" replay "$input" --frontend "$frontend" --map study --out "$dir/est.tum" \
          --report "$dir/replay.json" >"$dir/replay.out" 2>&1; then
          echo "loop_parameters: $name S=$S E=$E O=$O: $(tail -n 1 "$dir/replay.out")" >&2
          stop_services
          continue
        fi
        if [[ $name == sim ]]; then
          "$tether" eval "$dir/est.tum" --truth "$work/sim/robot_0/groundtruth.tum" --planar \
            --json "$dir/eval.json" >/dev/null
        else
          "$tether" eval "$dir/est.tum" --relations "$data_dir/laser2d/aces.relations" \
            --json "$dir/eval.json" >/dev/null
        fi
        stop_services
        printf '{"bench":"loop_parameters","dataset":"%s","S":%s,"E":%s,"O":%s,"replay":%s,"eval":%s}\n' \
          "$name" "$S" "$E" "$O" "$(tr -d '\n ' <"$dir/replay.json")" \
          "$(tr -d '\n ' <"$dir/eval.json")"
      done
    done
  done
done

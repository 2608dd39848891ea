#!/usr/bin/env bash
# The seed design's loop-closure parameter study: candidate and accepted loop counts, and the
# accuracy they lead to, over a grid of S (sample every S-th keyframe), E (largest distance
# between the estimates, m) and O (smallest estimated view overlap; 0 = no filter), on a
# simulated 2D office run (ATE against its ground truth) and on the ACES log (mean relation
# error against aces.relations, when ../shared/data is there). One JSON line per setting.
# Usage: bench/loop_parameters.sh [BUILD_DIR] [DATA_DIR] ["S values"] ["E values"] ["O values"]
set -euo pipefail
build_dir=${1:-build}
data_dir=${2:-../shared/data}
s_values=${3:-"1 2 3 4"}
e_values=${4:-"1 2 3 4 5"}
o_values=${5:-"0 0.45 0.5 0.55"}
tether="$build_dir/client/tether"
work=$(mktemp -d)
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

wait_address() {
  for _ in $(seq 1 100); do
    local address
    address=$(sed -n 's/^listening on //p' "$1")
    if [[ -n "$address" ]]; then echo "$address"; return; fi
    sleep 0.1
  done
  echo "loop_parameters: a service did not start" >&2
  exit 1
}

"$tether" simulate --preset office --seed 3 --lidar 2d -o "$work/sim" >/dev/null
datasets=("sim:$work/sim/robot_0")
if [[ -f "$data_dir/laser2d/aces.clf.bz2" ]]; then
  datasets+=("aces:$data_dir/laser2d/aces.clf.bz2")
else
  echo "loop_parameters: $data_dir/laser2d/aces.clf.bz2 is absent: the ACES rows are skipped" >&2
fi

run=0
for dataset in "${datasets[@]}"; do
  name=${dataset%%:*}
  source=${dataset#*:}
  for S in $s_values; do
    for E in $e_values; do
      for O in $o_values; do
        run=$((run + 1))
        dir="$work/run$run"
        mkdir -p "$dir"
        "$build_dir/server/tether-server" --listen 127.0.0.1:0 --data-dir "$dir/server" \
          >"$dir/server.out" 2>/dev/null &
        server_pid=$!
        backend=$(wait_address "$dir/server.out")
        "$build_dir/frontend/tether-frontend" --listen 127.0.0.1:0 --backend "$backend" \
          --data-dir "$dir/frontend" --loop-sample "$S" --loop-distance "$E" \
          --loop-overlap "$O" >"$dir/frontend.out" 2>/dev/null &
        frontend_pid=$!
        pids=("$server_pid" "$frontend_pid")
        frontend=$(wait_address "$dir/frontend.out")
        "$tether" replay "$source" --frontend "$frontend" --map study --out "$dir/est.tum" \
          --report "$dir/replay.json" >/dev/null 2>&1
        if [[ $name == sim ]]; then
          "$tether" eval "$dir/est.tum" --truth "$work/sim/robot_0/groundtruth.tum" --planar \
            --json "$dir/eval.json" >/dev/null
        else
          "$tether" eval "$dir/est.tum" --relations "$data_dir/laser2d/aces.relations" \
            --json "$dir/eval.json" >/dev/null
        fi
        kill -TERM "$frontend_pid" "$server_pid"
        wait "$frontend_pid" "$server_pid" 2>/dev/null || true
        pids=()
        printf '{"bench":"loop_parameters","dataset":"%s","S":%s,"E":%s,"O":%s,"replay":%s,"eval":%s}\n' \
          "$name" "$S" "$E" "$O" "$(tr -d '\n ' <"$dir/replay.json")" \
          "$(tr -d '\n ' <"$dir/eval.json")"
      done
    done
  done
done

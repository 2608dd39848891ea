#!/usr/bin/env bash
# Simulated multi-robot merges through the services: ROBOTS robots of a simulated office, each
# starting in its own odometry frame (unknown to the pipeline), streamed concurrently through
# tether-frontend into one map; place recognition proposes inter-robot closures, the backend's
# merge gate merges robots once 3 of them agree. One JSON line per seed:
#  - merged: every robot in one frame; "links": verified inter-robot closures and how many the
#    gate found consistent; "verdict": the gate's word on each pair of robots; "third_link_scan": per-robot scan index of the keyframe that
#    verified the third inter-robot closure (about when the first merge became possible);
#  - merged_ate_m: ATE RMSE of all robots' scan poses together, with ONE rigid alignment to the
#    world (what a shared map is worth); separate_ate_m: the same poses with one alignment per
#    robot (each robot's own map, as if its start frame were known); their ratio;
#  - false_merge: merged, yet the joint alignment is off (merged ATE > 3 x separate and > 0.5 m);
#  - links_check: bench/inter_robot_links on the relaxed graph: the inter-robot links within
#    0.3 m and 3 deg of the truth, and the shares of their scans on each other's surfaces,
#    correct and wrong links apart.
# Usage: [FRONTEND_FLAGS="..."] bench/merge_sim.sh [BUILD_DIR] [ROBOTS] [SCANS_PER_ROBOT] [SEEDS...]
set -euo pipefail
build_dir=${1:-build}
robots=${2:-2}
scans=${3:-600}
shift $(($# < 3 ? $# : 3))
seeds=("$@")
[[ ${#seeds[@]} -eq 0 ]] && seeds=(1 2 3)
tether="$build_dir/cli/tether"
work=$(mktemp -d)
source "$(dirname "$0")/../scripts/lib/services.sh"
trap 'stop_services; rm -rf "$work"' EXIT

ate_rmse() {  # ESTIMATE TRUTH -> translation RMSE
  rm -f "$work/eval.json"
  "$tether" eval "$1" --truth "$2" --json "$work/eval.json" >/dev/null || return 1
  tr -d '\n ' <"$work/eval.json" | sed -n 's/.*"translation_m":{[^}]*"rmse":\([0-9.eE+-]*\).*/\1/p'
}

for seed in "${seeds[@]}"; do
  run="$work/run_$seed"
  "$tether" simulate --preset office --seed "$seed" --robots "$robots" --lidar 3d \
    --max-scans "$scans" -o "$run" >/dev/null
  # shellcheck disable=SC2086  # FRONTEND_FLAGS: words for tether-frontend
  start_server_and_frontend "$work" "$build_dir" "$work/server_$seed" "$work/frontend_$seed" ${FRONTEND_FLAGS:-}
  backend=$BACKEND_ADDRESS
  frontend=$FRONTEND_ADDRESS
  replays=()
  for ((r = 0; r < robots; ++r)); do
    "$tether" replay "$run/robot_$r" --frontend "$frontend" --map fleet --compress \
      >/dev/null 2>&1 &
    replays+=($!)
  done
  for pid in "${replays[@]}"; do wait "$pid"; done
  summary=$("$tether" --server "$backend" graph optimize fleet --robust gnc)
  # Merged: every robot in one frame (a pair may stay unmerged when others link its robots).
  linked=$("$tether" --server "$backend" graph poses fleet | sed -n 's/^# anchor .* in one frame with //p' |
    head -n 1 | tr ',' '\n' | grep -c . || true)
  merged=false
  [[ $linked -eq $robots ]] && merged=true
  # A run without inter-robot links has no verdict.
  verdict=$(grep ' + ' <<<"$summary" | sed 's/^ *//; s/"//g' | paste -sd';' - || true)
  consistent=$(sed -n 's/.*merged, \([0-9]*\) of \([0-9]*\) inter-robot.*/\1/p' <<<"$summary" |
    awk '{ s += $1 } END { print s + 0 }')
  # Every robot's scan poses after the last relaxation, stamps offset per robot so that one
  # file holds them all (the robots record at the same times).
  : >"$work/all_est.tum"
  : >"$work/all_truth.tum"
  separate_sq=0
  poses=0
  for ((r = 0; r < robots; ++r)); do
    "$tether" export fleet --frontend "$frontend" --scan-poses --format tum --trajectory "robot_$r" \
      -o "$work/est_$r.tum" >/dev/null
    offset=$((r * 100000))
    for pair in "$work/est_$r.tum:$work/all_est.tum" "$run/robot_$r/groundtruth.tum:$work/all_truth.tum"; do
      awk -v o="$offset" 'BEGIN { CONVFMT = "%.9f" } !/^#/ && NF == 8 { $1 = sprintf("%.9f", $1 + o); print }' \
        "${pair%%:*}" >>"${pair#*:}"
    done
    rmse=$(ate_rmse "$work/est_$r.tum" "$run/robot_$r/groundtruth.tum")
    n=$(grep -vc '^#' "$work/est_$r.tum")
    separate_sq=$(awk -v s="$separate_sq" -v r="$rmse" -v n="$n" 'BEGIN { printf "%.12g", s + r * r * n }')
    poses=$((poses + n))
  done
  merged_ate=$(ate_rmse "$work/all_est.tum" "$work/all_truth.tum")
  separate_ate=$(awk -v s="$separate_sq" -v n="$poses" 'BEGIN { printf "%.6f", sqrt(s / n) }')
  # Verified inter-robot closures, by the scan index of the keyframe that found them.
  verified=$("$tether" loops fleet --frontend "$frontend" | grep -c 'place recognition' || true)
  third=$("$tether" loops fleet --frontend "$frontend" | grep 'place recognition' |
    sed -n 's/.*-> [0-9]* (scan \([0-9]*\)).*/\1/p' | sort -n | sed -n 3p || true)
  "$tether" export fleet --backend "$backend" --format g2o -o "$work/fleet.g2o" >/dev/null
  link_flags=()
  for ((r = 0; r < robots; ++r)); do
    link_flags+=(--truth "robot_$r=$run/robot_$r/groundtruth.tum" --run "robot_$r=$run/robot_$r")
  done
  links_json=$("$build_dir/bench/inter_robot_links" --graph "$work/fleet.g2o" "${link_flags[@]}")
  stop_services
  awk -v seed="$seed" -v robots="$robots" -v scans="$scans" -v merged="$merged" \
      -v links="$verified" -v links_check="$links_json" -v consistent="${consistent:-0}" -v third="${third:-null}" \
      -v m="$merged_ate" -v s="$separate_ate" -v verdict="$verdict" 'BEGIN {
    false_merge = (merged == "true" && m > 3 * s && m > 0.5) ? "true" : "false";
    printf "{\"bench\":\"merge_sim\",\"seed\":%d,\"robots\":%d,\"scans_per_robot\":%d,\"merged\":%s,\"links\":%d,\"consistent_links\":%d,\"third_link_scan\":%s,\"merged_ate_m\":%.4f,\"separate_ate_m\":%.4f,\"ratio\":%.3f,\"false_merge\":%s,\"verdict\":\"%s\",\"links_check\":%s}\n",
      seed, robots, scans, merged, links, consistent, third, m, s, m / s, false_merge, verdict, links_check }'
done

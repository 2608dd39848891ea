#!/usr/bin/env bash
# Loop-closure precision, recall and ATE of the whole pipeline over simulated office runs,
# several replays of each: the services' threads and the backend's live solves make a replay's
# loop closures depend on timing, so one run per seed can hide a failure that half the runs
# show. Each run: `tether simulate --preset office --seed N --lidar 2d|3d` (3D: 1000 scans),
# replayed through fresh tether-server and tether-frontend processes, then bench/loop_recall
# (with --run: the revisits the sensor could verify) and `tether eval` against the ground truth.
# One JSON line per run: {"bench":"loop_recall_runs","lidar","seed","run","precision",
# "precision_as_stated","recall","recall_any_partner","true_revisits","kept","wrong_kept",
# "ate_m","replay_s","frontend_flags"}, then one summary line per lidar and seed (the runs'
# worst precision and recall, their ATE range). FRONTEND_FLAGS go to every tether-frontend
# (a study of a loop parameter: "--loop-overlap 0.4").
# Usage: bench/loop_recall_runs.sh [BUILD_DIR] ["lidars": 2d and/or 3d] ["seeds"] [RUNS]
#                                  ["FRONTEND_FLAGS"]
set -euo pipefail
build_dir=${1:-build}
lidars=${2:-"3d"}
seeds=${3:-"3 5 7 9 11"}
runs=${4:-3}
read -r -a frontend_flags <<<"${5:-}"
tether="$build_dir/cli/tether"
work=$(mktemp -d)
source "$(dirname "$0")/../scripts/lib/services.sh"
trap 'stop_services; rm -rf "$work"' EXIT

for lidar in $lidars; do
  for seed in $seeds; do
    sim="$work/sim_${lidar}_$seed"
    limit=()
    [[ $lidar == 3d ]] && limit=(--max-scans 1000)
    "$tether" simulate --preset office --seed "$seed" --lidar "$lidar" "${limit[@]}" -o "$sim" >/dev/null
    robot="$sim/robot_0"
    summary="$work/summary_${lidar}_$seed"
    : >"$summary"
    for run in $(seq 1 "$runs"); do
      dir="$work/run_${lidar}_${seed}_$run"
      mkdir -p "$dir"
      start_server_and_frontend "$dir" "$build_dir" "$dir/server" "$dir/frontend" "${frontend_flags[@]}"
      backend=$BACKEND_ADDRESS
      frontend=$FRONTEND_ADDRESS
      if ! "$tether" replay "$robot" --frontend "$frontend" --backend "$backend" --map runs \
        --out "$dir/est.tum" --graph-out "$dir/graph.g2o" --report "$dir/replay.json" \
        >"$dir/replay.out" 2>&1; then
        echo "loop_recall_runs: $lidar seed $seed run $run: $(tail -n 1 "$dir/replay.out")" >&2
        stop_services
        exit 1
      fi
      stop_services
      "$build_dir/bench/loop_recall" --graph "$dir/graph.g2o" --report "$dir/replay.json" \
        --truth "$robot/groundtruth.tum" --run "$robot" >"$dir/recall.json"
      "$tether" eval "$dir/est.tum" --truth "$robot/groundtruth.tum" --json "$dir/eval.json" >/dev/null
      python3 - "$lidar" "$seed" "$run" "$dir" "$summary" "${5:-}" <<'EOF'
import json, sys
lidar, seed, run, folder, summary, flags = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5], sys.argv[6]
recall = json.load(open(folder + "/recall.json"))
ate = json.load(open(folder + "/eval.json"))["ate"]["translation_m"]["rmse"]
replay = json.load(open(folder + "/replay.json"))
line = {"bench": "loop_recall_runs", "lidar": lidar, "seed": seed, "run": run,
        "precision": recall["precision"], "precision_as_stated": recall["precision_as_stated"],
        "recall": recall["recall"], "recall_any_partner": recall["recall_any_partner"],
        "true_revisits": recall["true_revisits"], "kept": recall["kept"],
        "wrong_kept": len(recall["wrong_kept"]), "ate_m": ate, "replay_s": replay["seconds"],
        "frontend_flags": flags}
print(json.dumps(line), flush=True)
with open(summary, "a") as f:
    f.write(json.dumps(line) + "\n")
EOF
    done
    python3 - "$summary" <<'EOF'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
print(json.dumps({"bench": "loop_recall_runs", "lidar": rows[0]["lidar"], "seed": rows[0]["seed"],
                  "frontend_flags": rows[0]["frontend_flags"], "runs": len(rows),
                  "min_precision": min(r["precision"] for r in rows),
                  "min_precision_as_stated": min(r["precision_as_stated"] for r in rows),
                  "min_recall": min(r["recall"] for r in rows),
                  "min_recall_any_partner": min(r["recall_any_partner"] for r in rows),
                  "ate_m": [min(r["ate_m"] for r in rows), max(r["ate_m"] for r in rows)]}))
EOF
  done
done

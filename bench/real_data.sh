#!/usr/bin/env bash
# The whole pipeline on every real laser log in ../shared/data/laser2d (aces, intel, fr079),
# several replays each: every replay through fresh tether-server and tether-frontend processes
# with default settings, then `tether eval --relations` against the log's ground-truth
# relations (Kuemmerle et al. 2009) and a plot of the map: the optimised trajectory and its
# loop closures, axes in metres, a legend, the figure in the title (bench/plot_map.py, with
# Debian's python3-matplotlib). FRONTEND_FLAGS go to every tether-frontend (a study of a
# loop-closure setting: "--planar-submaps-only").
# One JSON line per replay: {"bench":"real_data","log","run","relations","translation_m":
# {"mean","median","max"},"rotation_deg":{"mean","median"},"scans","keyframes",
# "loops_verified","loops_rejected_by_backend","stamps_stepping_back","stamps_repeated",
# "skipped","scans_per_second","replay_s","plot","frontend_flags","replay_flags"}, then one summary line per log: every
# replay's mean translation error, the worst, and the spread.
# A replay that fails prints its line with "error" and the script goes on; it exits 1 at the end.
# A log named NAME.bag replays the same log from its ROS 1 bag (laser2d/bags/NAME.orig.bag)
# against the same relations: "aces.bag intel.bag fr079.bag".
# The real 3D keyframe sequences (lidar3d/hku_mb, lidar3d/riverside02; LiDAR alone, no wheels)
# are compared with the source's own poses (another system's result: a reference, not truth):
# ATE RMSE after SE(3) alignment of `tether odometry` (odometry only) and of the replay through
# both services (with loop closures): {"ate_m":{"odometry","with_loops"},"ate_percent_of_path"},
# and the odometry edges' NEES against the same poses ({"odometry_nees"}). REPLAY_FLAGS (environment) go
# to every `tether replay` (a study of how a recording is read: "--odometry-at latest").
# Usage: bench/real_data.sh [BUILD_DIR] ["logs"] [RUNS] [OUT_DIR] ["FRONTEND_FLAGS"]
set -euo pipefail
build_dir=${1:-build}
logs=${2:-"aces intel fr079 hku_mb riverside02"}
runs=${3:-3}
out_dir=${4:-out/real_data}
read -r -a frontend_flags <<<"${5:-}"
read -r -a replay_flags <<<"${REPLAY_FLAGS:-}"
shared=$(cd "$(dirname "$0")/.." && pwd)/../shared/data
data=$shared/laser2d
tether="$build_dir/cli/tether"
if [[ ! -d "$data" ]]; then
  echo "real_data: $data is absent (the shared data folder beside the repository)" >&2
  exit 2
fi
mkdir -p "$out_dir"
work=$(mktemp -d)
source "$(dirname "$0")/../scripts/lib/services.sh"
trap 'stop_services; rm -rf "$work"' EXIT
failed=0

for log in $logs; do
  sequence=""
  case "$log" in
    *.bag) name=${log%.bag}; recording="$data/bags/$name.orig.bag" ;;
    hku_mb | riverside02) name=$log; sequence="$shared/lidar3d/$log"; recording=$sequence ;;
    *) name=$log; recording="$data/$log.clf.bz2" ;;
  esac
  summary="$work/summary_$log"
  : >"$summary"
  for run in $(seq 1 "$runs"); do
    dir="$work/run_${log}_$run"
    mkdir -p "$dir"
    start_server_and_frontend "$dir" "$build_dir" "$dir/server" "$dir/frontend" "${frontend_flags[@]}"
    start=$(date +%s.%N)
    if ! "$tether" replay "$recording" "${replay_flags[@]}" --frontend "$FRONTEND_ADDRESS" \
      --backend "$BACKEND_ADDRESS" --map "$name" --out "$dir/est.tum" \
      --graph-out "$dir/graph.g2o" --report "$dir/replay.json" >"$dir/replay.out" 2>&1; then
      stop_services
      python3 -c 'import json,sys; print(json.dumps({"bench":"real_data","log":sys.argv[1],"run":int(sys.argv[2]),"error":sys.argv[3][-300:]}))' \
        "$log" "$run" "$(tail -n 1 "$dir/replay.out")"
      failed=1
      continue
    fi
    stop_services
    replay_s=$(echo "$(date +%s.%N) - $start" | bc)
    plot="$out_dir/${log}_run$run.png"
    if [[ -n "$sequence" ]]; then
      reference=(--truth "$sequence/optimized_poses.txt" --truth-format kitti --truth-times "$sequence/times.txt")
      "$tether" odometry "$sequence" --out "$dir/odometry.tum" --report "$dir/odometry.json" \
        --truth "$sequence/optimized_poses.txt" --truth-times "$sequence/times.txt" >"$dir/odometry.out" 2>&1
      "$tether" eval "$dir/odometry.tum" "${reference[@]}" --json "$dir/eval_odometry.json" >"$dir/eval_odometry.out"
      "$tether" eval "$dir/est.tum" "${reference[@]}" --json "$dir/eval.json" >"$dir/eval.out"
      python3 - "$log" "$run" "$dir" "$summary" "$plot" "$replay_s" "$sequence" <<'EOF'
import json, math, sys
log, run, folder, summary, plot, replay_s, sequence = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5], float(sys.argv[6]), sys.argv[7]
odo = json.load(open(folder + "/eval_odometry.json"))["ate"]["translation_m"]
loops = json.load(open(folder + "/eval.json"))["ate"]["translation_m"]
rp = json.load(open(folder + "/replay.json"))
op = json.load(open(folder + "/odometry.json"))
ref = [[float(v) for v in l.split()] for l in open(sequence + "/optimized_poses.txt") if l.strip()]
path_m = sum(math.dist([a[3], a[7], a[11]], [b[3], b[7], b[11]]) for a, b in zip(ref, ref[1:]))
line = {"bench": "real_data", "log": log, "run": run, "reference": "optimized_poses.txt",
        "path_m": round(path_m, 1),
        "ate_m": {"odometry": odo["rmse"], "with_loops": loops["rmse"]},
        "ate_percent_of_path": {"odometry": 100 * odo["rmse"] / path_m, "with_loops": 100 * loops["rmse"] / path_m},
        "scans": rp["scans"], "keyframes": rp["keyframes"], "loops_verified": rp["loops_verified"],
        "loops_rejected_by_backend": rp["loops_rejected_by_backend"], "skipped": rp["skipped"],
        "odometry_nees": {"median": op["nees"]["median"], "mean": op["nees"]["mean"], "dof": op["nees"]["dof"],
                          "fraction_within_95": op["nees"]["fraction_within_95"]},
        "scans_per_second": rp["scans_per_second"], "odometry_scans_per_second": op["scans_per_second"],
        "replay_s": round(replay_s, 1), "plot": plot}
print(json.dumps(line), flush=True)
with open(summary, "a") as f:
    f.write(json.dumps(line) + "\n")
EOF
      ate=$(python3 -c 'import json,sys; print("%.2f" % json.load(open(sys.argv[1]))["ate"]["translation_m"]["rmse"])' "$dir/eval.json")
      title="$log, replay $run: ATE $ate m against the source's poses"
    else
      "$tether" eval "$dir/est.tum" --relations "$data/$name.relations" --json "$dir/eval.json" \
        >"$dir/eval.out"
      python3 - "$log" "$run" "$dir" "$summary" "$plot" "$replay_s" "${5:-}" <<'EOF'
import json, os, sys
log, run, folder, summary, plot, replay_s, flags = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5], float(sys.argv[6]), sys.argv[7]
ev = json.load(open(folder + "/eval.json"))["relations"]
rp = json.load(open(folder + "/replay.json"))
t, r = ev["translation_m"], ev["rotation_deg"]
line = {"bench": "real_data", "log": log, "run": run,
        "relations": ev["matched"], "relations_total": ev["total"],
        "translation_m": {"mean": t["mean"], "median": t["median"], "max": t["max"]},
        "rotation_deg": {"mean": r["mean"], "median": r["median"]},
        "scans": rp["scans"], "keyframes": rp["keyframes"],
        "loops_verified": rp["loops_verified"],
        "loops_rejected_by_backend": rp["loops_rejected_by_backend"],
        "stamps_stepping_back": rp.get("stamps_stepping_back", 0),
        "stamps_repeated": rp.get("stamps_repeated", 0), "skipped": rp["skipped"],
        "scans_per_second": rp["scans_per_second"], "replay_s": round(replay_s, 1), "plot": plot,
        "frontend_flags": flags, "replay_flags": os.environ.get("REPLAY_FLAGS", "")}
print(json.dumps(line), flush=True)
with open(summary, "a") as f:
    f.write(json.dumps(line) + "\n")
EOF
      mean=$(python3 -c 'import json,sys; print("%.3f" % json.load(open(sys.argv[1]))["relations"]["translation_m"]["mean"])' "$dir/eval.json")
      title="$log, replay $run: mean relation error $mean m${5:+ ($5)}${REPLAY_FLAGS:+ ($REPLAY_FLAGS)}"
    fi
    /usr/bin/python3 "$(dirname "$0")/plot_map.py" "$dir/est.tum" "$dir/graph.g2o" "$plot" "$title"
    cp "$dir/est.tum" "$out_dir/${log}_run$run.tum"
    cp "$dir/graph.g2o" "$out_dir/${log}_run$run.g2o"
  done
  python3 - "$summary" "$log" <<'EOF'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
if rows and "ate_m" in rows[0]:
    for kind in ("odometry", "with_loops"):
        values = [r["ate_m"][kind] for r in rows]
        print(json.dumps({"bench": "real_data", "log": sys.argv[2], "runs": len(rows), "kind": kind,
                          "ate_m": values, "worst_ate_m": max(values), "spread_m": max(values) - min(values)}))
elif rows:
    means = [r["translation_m"]["mean"] for r in rows]
    print(json.dumps({"bench": "real_data", "log": sys.argv[2], "runs": len(rows),
                      "translation_mean_m": means, "worst_translation_mean_m": max(means),
                      "spread_m": max(means) - min(means),
                      "worst_rotation_mean_deg": max(r["rotation_deg"]["mean"] for r in rows)}))
EOF
done
exit $failed

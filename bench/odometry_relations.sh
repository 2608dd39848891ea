#!/usr/bin/env bash
# Local accuracy of the planar odometry on the real laser logs, without services or loop
# closure: `tether odometry` over each CARMEN log of ../shared/data/laser2d, then the log's
# ground-truth relations (Kuemmerle et al. 2009) between poses at most MAX_INTERVAL seconds
# apart (`tether eval --relations-max-interval`): the errors that scan-to-keyframe
# registration and its fusion with the wheels make, which is most of a whole map's relation
# error. The raw wheel odometry of each log is scored the same way (from the log's own
# FLASER odometry poses). ODOMETRY_FLAGS (environment) go to every `tether odometry`
# ("--scan-neighbors 20", "--wheel-overrule-margin 1e9", "--no-wheel-odometry"); SIM_SEEDS
# (environment, e.g. "3 5") also runs simulated 2D office, corridor and warehouse runs of
# those seeds and prints their ATE.
# One JSON line per log: {"bench":"odometry_relations","log","max_interval_s","relations",
# "translation_m":{"mean","median"},"rotation_deg":{"mean","median"},"wheels_translation_m":
# {"mean","median"},"flags"}; per simulated run {"bench":"odometry_relations","sim","seed",
# "ate_m","flags"}.
# Usage: bench/odometry_relations.sh [BUILD_DIR] ["logs"] [MAX_INTERVAL_S]
set -euo pipefail
build_dir=${1:-build}
logs=${2:-"aces intel fr079"}
max_interval=${3:-2}
read -r -a flags <<<"${ODOMETRY_FLAGS:-}"
data=$(cd "$(dirname "$0")/.." && pwd)/../shared/data/laser2d
tether="$build_dir/cli/tether"
if [[ ! -d "$data" ]]; then
  echo "odometry_relations: $data is absent (the shared data folder beside the repository)" >&2
  exit 2
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

for log in $logs; do
  "$tether" odometry "$data/$log.clf.bz2" "${flags[@]}" --out "$work/$log.tum" >/dev/null
  "$tether" eval "$work/$log.tum" --relations "$data/$log.relations" \
    --relations-max-interval "$max_interval" --json "$work/$log.json" >/dev/null
  # The CARMEN log as a trajectory: its FLASER lines' odometry poses.
  "$tether" eval "$data/$log.clf.bz2" --estimate-format carmen --relations "$data/$log.relations" \
    --relations-max-interval "$max_interval" --json "$work/${log}_wheels.json" >/dev/null
  python3 - "$log" "$max_interval" "$work/$log.json" "$work/${log}_wheels.json" "${ODOMETRY_FLAGS:-}" <<'EOF'
import json, sys
log, interval, estimate, wheels, flags = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5]
r = json.load(open(estimate))["relations"]
w = json.load(open(wheels))["relations"]
pick = lambda s: {"mean": s["mean"], "median": s["median"]}
print(json.dumps({"bench": "odometry_relations", "log": log, "max_interval_s": interval,
                  "relations": r["matched"], "translation_m": pick(r["translation_m"]),
                  "rotation_deg": pick(r["rotation_deg"]),
                  "wheels_translation_m": pick(w["translation_m"]), "flags": flags}))
EOF
done

for seed in ${SIM_SEEDS:-}; do
  for preset in office corridor warehouse; do
    rm -rf "$work/run"
    "$tether" simulate --preset "$preset" --seed "$seed" --lidar 2d -o "$work/run" >/dev/null
    "$tether" odometry "$work/run/robot_0" "${flags[@]}" --out "$work/sim.tum" >/dev/null
    "$tether" eval "$work/sim.tum" --truth "$work/run/robot_0/groundtruth.tum" --json "$work/sim.json" >/dev/null
    python3 - "$preset" "$seed" "$work/sim.json" "${ODOMETRY_FLAGS:-}" <<'EOF'
import json, sys
preset, seed, report, flags = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
ate = json.load(open(report))["ate"]["translation_m"]["rmse"]
print(json.dumps({"bench": "odometry_relations", "sim": preset, "seed": seed, "ate_m": ate, "flags": flags}))
EOF
  done
done

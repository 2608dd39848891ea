#!/usr/bin/env bash
# Incremental relaxation through the API: each pose graph of ../shared/data/posegraph (or the
# ones named) streamed node by node into a live map of a fresh tether-server by
# `tether graph stream`, one JSON line per file (total_s, update latencies after each write's
# acknowledgement, final chi2 against a batch solve; see client/stream_command.cc).
# Usage: bench/incremental.sh [BUILD_DIR] [NAME...]   (default: city10000 manhattan sphere2500)
set -euo pipefail
build_dir=${1:-build}
shift $(($# < 1 ? $# : 1))
names=("$@")
[[ ${#names[@]} -eq 0 ]] && names=(city10000 manhattan sphere2500)
data="$(dirname "$0")/../../shared/data/posegraph"
if [[ ! -d "$data" ]]; then
  echo "incremental: $data is absent (the shared pose-graph benchmarks)" >&2
  exit 1
fi
work=$(mktemp -d)
source "$(dirname "$0")/../scripts/lib/services.sh"
trap 'stop_services; rm -rf "$work"' EXIT
start_service server "$work" "$build_dir/server/tether-server" --listen 127.0.0.1:0 --data-dir "$work/data"
for name in "${names[@]}"; do
  "$build_dir/cli/tether" --server "$SERVICE_ADDRESS" graph stream "$data/$name.g2o" "incremental-$name" \
    --json "$work/$name.json" >&2
  cat "$work/$name.json"
done

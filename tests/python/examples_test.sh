#!/usr/bin/env bash
# The Python examples against real services: a simulated planar run streamed from numpy through
# a tether-frontend (its ATE must be that of a working pipeline), a g2o graph relaxed on the
# tether-server and plotted. Usage: examples_test.sh BUILD_DIR PYTHON
set -euo pipefail
build=$1
python=$2
repo=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
source "$repo/scripts/lib/services.sh"
trap 'stop_services; rm -rf "$work"' EXIT
export PYTHONPATH="$build/python:$repo/tests/python"
"$build/cli/tether" simulate --preset office --seed 2 --lidar 2d --max-scans 100 -o "$work/run" >/dev/null
"$python" -c "import test_client, sys; test_client.write_square_loop(sys.argv[1], outlier=True)" "$work/square.g2o"
mkdir -p "$work/logs"
start_server_and_frontend "$work/logs" "$build" "$work/server" "$work/frontend"
streamed=$("$python" "$repo/examples/python/stream_simulated_run.py" "$FRONTEND_ADDRESS" "$work/run/robot_0")
echo "$streamed"
relaxed=$("$python" "$repo/examples/python/relax_g2o.py" "$BACKEND_ADDRESS" "$work/square.g2o" "$work/square.png")
echo "$relaxed"
ate=$(sed -n 's/.*ATE \([0-9.]*\) m.*/\1/p' <<<"$streamed")
[[ -n "$ate" ]] || { echo "examples: no ATE printed"; exit 1; }
"$python" -c "import sys; sys.exit(0 if float(sys.argv[1]) < 0.05 else 1)" "$ate" ||
  { echo "examples: ATE $ate m, above the 0.05 m a working pipeline reaches here"; exit 1; }
grep -q "1 edges rejected" <<<"$relaxed" || { echo "examples: the false loop closure was not rejected"; exit 1; }
[[ -s "$work/square.png" ]] || { echo "examples: no plot written"; exit 1; }
echo "examples: 2 passed, 0 failed"

# Sourced by scripts/demo and the bench scripts: start Tether's services on free loopback ports
# and stop them again. start_service sets SERVICE_ADDRESS; call it directly, not in $(...), so
# that SERVICE_PIDS keeps the process for stop_services.

SERVICE_PIDS=()
SERVICE_ADDRESS=""

# start_service NAME LOG_DIR COMMAND...: runs COMMAND in the background, its stdout in
# LOG_DIR/NAME.stdout and stderr in LOG_DIR/NAME.log, and waits for "listening on HOST:PORT".
start_service() {
  local name=$1 log_dir=$2
  shift 2
  "$@" >"$log_dir/$name.stdout" 2>"$log_dir/$name.log" &
  SERVICE_PIDS+=($!)
  SERVICE_ADDRESS=""
  for _ in $(seq 1 100); do
    SERVICE_ADDRESS=$(sed -n 's/^listening on //p' "$log_dir/$name.stdout")
    [[ -n "$SERVICE_ADDRESS" ]] && return 0
    sleep 0.1
  done
  echo "$name did not start; see $log_dir/$name.log" >&2
  exit 1
}

# start_server_and_frontend LOG_DIR BUILD_DIR SERVER_DATA FRONTEND_DATA [FRONTEND_FLAG...]:
# tether-server, and a tether-frontend delivering to it, on free loopback ports; sets
# BACKEND_ADDRESS and FRONTEND_ADDRESS. Call it directly, as start_service.
start_server_and_frontend() {
  local log_dir=$1 build_dir=$2 server_data=$3 frontend_data=$4
  shift 4
  start_service server "$log_dir" "$build_dir/server/tether-server" --listen 127.0.0.1:0 \
    --data-dir "$server_data"
  BACKEND_ADDRESS=$SERVICE_ADDRESS
  start_service frontend "$log_dir" "$build_dir/frontend/tether-frontend" --listen 127.0.0.1:0 \
    --backend "$BACKEND_ADDRESS" --data-dir "$frontend_data" "$@"
  FRONTEND_ADDRESS=$SERVICE_ADDRESS
}

# SIGTERM to every service started, then wait for them to drain.
stop_services() {
  local pid
  for pid in "${SERVICE_PIDS[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  for pid in "${SERVICE_PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
  SERVICE_PIDS=()
}

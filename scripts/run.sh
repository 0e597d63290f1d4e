#!/usr/bin/env bash
# The main job: set up, start the bipgait node in the background on loopback-only DDS
# in a domain of its own, ask it for the gait at 0.4 m/s (or the speed given as the
# first argument) with `bipgait request` (a cold solve takes tens of seconds; later runs are
# served from the cache in out/cache), print the answer's figures and the path of the
# rosbag2 recording of the gait, stop the node cleanly.
# Node output: build/run/node.log; the node's cache and bags: out/ (BIPGAIT_OUT).
# Exits 0 when the node served a gait and stopped cleanly.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
speed="${1:-0.4}"
scripts/setup.sh

# Keep DDS on this machine, in a domain of our own (101..200: tests use 1..100).
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS ROS_DISCOVERY_SERVER \
  FASTRTPS_DEFAULT_PROFILES_FILE FASTDDS_DEFAULT_PROFILES_FILE
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${BIPGAIT_DOMAIN_ID:-$((101 + $$ % 100))}"
run_dir="$repo/build/run"
out="${BIPGAIT_OUT:-$repo/out}"
mkdir -p "$run_dir"
export ROS_LOG_DIR="$run_dir/ros_log"
bin="$repo/.venv/bin"

echo "run.sh: starting bipgait_node (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, loopback only; log build/run/node.log)"
"$bin/bipgait_node" --ros-args --params-file "$repo/config/bipgait_node.yaml" \
  -p "cache_dir:=$out/cache" -p "bag_dir:=$out/bags" </dev/null >"$run_dir/node.log" 2>&1 &
node_pid=$!

# stop_node: SIGINT, then SIGTERM, then SIGKILL (+ Fast DDS shared-memory clean-up).
node_rc=""
stop_node() {
  [ -n "$node_pid" ] || return 0
  local sig
  for sig in INT TERM KILL; do
    kill -0 "$node_pid" 2>/dev/null || break
    kill -s "$sig" "$node_pid" 2>/dev/null || true
    for _ in $(seq 100); do kill -0 "$node_pid" 2>/dev/null || break; sleep 0.1; done
    if [ "$sig" != INT ]; then "$bin/fastdds" shm clean >/dev/null 2>&1 || true; fi
  done
  node_rc=0
  wait "$node_pid" || node_rc=$?
  node_pid=""
}
trap stop_node EXIT

echo "run.sh: bipgait request --speed $speed"
set +e
"$bin/bipgait" request --speed "$speed" --timeout "${BIPGAIT_TIMEOUT:-900}" | tee "$run_dir/answer.txt"
request_rc=${PIPESTATUS[0]}
set -e
stop_node
echo "run.sh: node stopped (exit code $node_rc)"
if [ "$request_rc" -ne 0 ] || [ "$node_rc" -ne 0 ]; then
  echo "run.sh: FAILED (request exit code $request_rc, node exit code $node_rc); node log:" >&2
  cat "$run_dir/node.log" >&2
  exit 1
fi
bag="$(sed -n 's/^bag_path: //p' "$run_dir/answer.txt")"
if [ "$request_rc" -eq 0 ] && [ -n "$bag" ]; then
  echo "run.sh: done: the gait is recorded in $bag (replay: .venv/bin/bipgait replay $bag)"
else
  echo "run.sh: done: the node served the gait but could not record it (see the answer above)"
fi

#!/usr/bin/env bash
# Run every launch-level test in test/rostest/*.test with rostest. rostest starts its own master
# on a free port; ROS_HOME, logs and results go to a temporary directory removed afterwards.
# Usage (inside the workspace environment, see scripts/rosenv.sh): run_rostests.sh [FILE.test...]
set -u
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
tmp="$(mktemp -d -t semantic_mapping_rostest.XXXXXX)"
trap 'rm -rf "$tmp"' EXIT
export ROS_HOME="$tmp/ros_home" ROS_LOG_DIR="$tmp/log" ROS_TEST_RESULTS_DIR="$tmp/results"
export ROS_IP=127.0.0.1 PYTHONUNBUFFERED=1
unset ROS_MASTER_URI ROS_HOSTNAME
mkdir -p "$ROS_HOME" "$ROS_LOG_DIR"
if [ $# -gt 0 ]; then tests=("$@"); else tests=("$root"/test/rostest/*.test); fi
passed=0; failed=0; failures=()
for t in "${tests[@]}"; do
  name="$(basename "$t" .test)"
  start=$(date +%s)
  if rostest semantic_mapping "$(basename "$t")" > "$tmp/$name.out" 2>&1; then
    passed=$((passed + 1)); echo "rostest $name: ok ($(( $(date +%s) - start )) s)"
  else
    failed=$((failed + 1)); failures+=("$name")
    echo "rostest $name: FAILED ($(( $(date +%s) - start )) s)"; tail -60 "$tmp/$name.out"
    for f in "$ROS_LOG_DIR"/latest/*.log; do [ -f "$f" ] && { echo "--- $f"; tail -20 "$f"; }; done
  fi
done
echo "rostest: $passed passed, $failed failed"
[ "$failed" -eq 0 ]

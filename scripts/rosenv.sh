#!/usr/bin/env bash
# Run a command inside the package's environment: the catkin workspace in .ws (generated
# messages, ROS_PACKAGE_PATH) and the venv's interpreter first on PATH.
# Usage: scripts/rosenv.sh COMMAND [ARGS...]
set -e
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -f "$root/.ws/devel/setup.bash" ]; then
  echo "no catkin workspace in $root/.ws: run 'make setup' first" >&2
  exit 2
fi
# setup.bash reads the positional arguments: keep the command apart while sourcing it
cmd=("$@")
set --
# shellcheck disable=SC1091
source "$root/.ws/devel/setup.bash"
export VIRTUAL_ENV="$root/.venv"
# the shared test data and model (launch files default to it); keep a caller's choice
export SEMANTIC_MAPPING_SHARED="${SEMANTIC_MAPPING_SHARED:-$(cd "$root/.." && pwd)/shared}"
export PATH="$root/.venv/bin:$PATH"
exec "${cmd[@]}"

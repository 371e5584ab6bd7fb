#!/usr/bin/env bash
# make demo: the main job, through `ros2 run sbj_bringup demo` (see README).
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
set +u
# shellcheck source=/dev/null
source sbj_ws/setup.bash
set -u
args=()
if [ "${FULL:-0}" = 1 ]; then args+=(--full); fi
exec ros2 run sbj_bringup demo "${args[@]}"

#!/usr/bin/env bash
# The README's main-job command: set up (idempotent), then run the main job on the shipped
# defaults (`obb-fabric demo`). Extra arguments go to `obb-fabric demo`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/setup.sh"
export AMENT_PREFIX_PATH=$root/.venv RMW_IMPLEMENTATION=rmw_fastrtps_cpp
exec "$root/.venv/bin/obb-fabric" demo "$@"

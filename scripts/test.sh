#!/usr/bin/env bash
# The README's test command: set up (idempotent), then run the test suite (slow tests skipped).
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -k bag` or `-m slow`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/setup.sh"
cd "$root"
export AMENT_PREFIX_PATH=$root/.venv RMW_IMPLEMENTATION=rmw_fastrtps_cpp
marker=(-m "not slow")
for arg in "$@"; do [ "$arg" = "-m" ] && marker=(); done
exec "$root/.venv/bin/python" -m pytest -q -p no:cacheprovider "${marker[@]}" "$@" test

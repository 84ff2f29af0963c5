#!/usr/bin/env bash
# The test command: sets up .venv if needed, then runs every package's tests.
# Extra arguments go to pytest (e.g. scripts/test.sh -k lugre -x).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/scripts/setup.sh"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
cd "$repo"
# importlib mode: the packages have test files of the same basename.
exec "$repo/.venv/bin/python" -m pytest --import-mode=importlib -p no:cacheprovider \
  ehas_ws/src/ehas_graph/test ehas_ws/src/ehas_plant/test ehas_ws/src/ehas_fuzzy_controller/test \
  ehas_ws/src/ehas_load_profile/test ehas_ws/src/ehas_log/test ehas_ws/src/ehas_pso_tuner/test \
  ehas_ws/src/ehas_bringup/test study/test "$@"

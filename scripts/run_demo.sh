#!/usr/bin/env bash
# The main job. Until the tuner lands this is the plant-only demo: an open-loop valve step at
# X0 = 8e-5 m and 235e-5 m, printed and plotted into --out DIR (default out/demo).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/scripts/setup.sh"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
exec "$repo/.venv/bin/python" -m ehas_plant.demo "$@"

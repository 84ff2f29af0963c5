#!/usr/bin/env bash
# Benchmarks: scripts/bench.sh [NAME ...] prints one JSON line per figure:
#   {"figure": NAME, "value": NUMBER, "unit": UNIT}
# With no NAME every registered figure runs; scripts/bench.sh --list names them.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/scripts/setup.sh" >&2
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
exec "$repo/.venv/bin/python" "$repo/scripts/bench.py" "$@"

#!/usr/bin/env bash
# The main job: FLC against PSO-FLC at X0 = 235e-5 m. Sets up the venv if needed, starts the node
# graph on an isolated ROS domain, runs the default gains through it, tunes with APSO, verifies
# the best gains through the graph and writes logs, results, parameter file and figures into
# --out DIR (default out/demo-<timestamp>). Options: --help; documentation: docs/demo.md.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/scripts/setup.sh"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
# exec: Ctrl-C and SIGTERM reach the demo itself, which stops every node it started by PID.
exec "$repo/.venv/bin/python" -m ehas_bringup.demo "$@"

#!/usr/bin/env bash
# Start the node graph (plant, fuzzy_controller, load_profile), each in its own process.
#
#   scripts/run_sim.sh [--mode sim|realtime] [--x0 M] [--ki K] [--kp K] [--ku V]
#                      [--scenario excavator|FILE] [--duration S] [--log-dir DIR]
#                      [--namespace NS] [--episode [--record FILE]] [--no-plant]
#                      [--pin-cpu CPU|auto|none]
#                      [--composed]
#                      [-p NODE:NAME:=VALUE ...]
#
# The graph starts through the project's one launcher (ehas_bringup.launcher.start_graph,
# via the run_graph tool; `ros2 run ehas_bringup run_graph` on an install, or
# `ros2 launch ehas_bringup sim_graph.launch.py`). Each node's log goes to
# DIR/<node>_node.log (default: a new directory under ~/.local/state/ehas/run_graph, or
# $XDG_STATE_HOME/ehas/run_graph; printed) and to the terminal, prefixed with the node name.
# Bad options exit with status 2, also a value a node refuses at start. Ctrl-C (or SIGTERM)
# stops the controller first (it publishes 0 V), then the load profile and the plant, each by
# its PID; nothing is left behind. With --episode the graph is reset, runs one episode of
# --duration seconds, prints its result and exits (status 0 if completed); --record FILE also
# writes that episode's MCAP log (the graph client's recording) to FILE. --no-plant starts
# only the controller and the load profile (in realtime mode), for a real actuator driver that
# takes the plant's place (docs/driver.md). --pin-cpu runs the plant and the controller on one
# CPU (taskset); auto does so in sim mode on the highest CPU allowed (if more than one is);
# none, the default, never pins. --composed (sim mode) runs the plant and the controller in one
# lockstep_pair process, the sim graph's fast path (same nodes, topics and parameters).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) sed -n '2,25p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
bash "$repo/scripts/setup.sh" >/dev/null
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
source "$repo/scripts/ros_env.sh"
export PYTHONUNBUFFERED=1 RCUTILS_LOGGING_BUFFERED_STREAM=0
exec "$repo/.venv/bin/python" -m ehas_bringup.run_graph "$@"

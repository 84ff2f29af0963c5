#!/usr/bin/env bash
# The command-line tools of the packages, for machines without `ros2 run`: every tool in scripts/
# that is not a shell script of its own (fis, identify, info, param, plot, record, repair,
# replay, topic_echo) is a link to this file, which runs the tool named like the link. Each tool
# has --help; `ros2 run <package> <tool>` runs the same module on an install
# (docs/architecture.md).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
tool="$(basename "$0")"
case "$tool" in
  fis) module=ehas_fuzzy_controller.fis_cli ;;
  info|plot|record|repair|replay) module="ehas_log.bag.$tool" ;;
  topic_echo) module=ehas_log.topic_echo ;;
  param) module=ehas_bringup.param ;;
  identify) module=ehas_pso_tuner.identify ;;
  *) echo "tool.sh: run it through one of its links in scripts/ (fis, identify, info, param, plot," \
       "record, repair, replay, topic_echo), not as $tool" >&2
     exit 2 ;;
esac
# Quiet unless setup fails: the tools' output must stay parseable.
if ! setup_log="$(bash "$repo/scripts/setup.sh" 2>&1)"; then
  echo "$setup_log" >&2
  exit 1
fi
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
# fis reads and writes files only; the others may join a graph, which stays on this host unless
# the caller chose otherwise.
if [[ "$tool" != fis ]]; then source "$repo/scripts/ros_env.sh"; fi
exec "$repo/.venv/bin/python" -m "$module" "$@"

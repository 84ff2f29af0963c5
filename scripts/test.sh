#!/usr/bin/env bash
# The test command: sets up .venv if needed, then runs every package's tests.
# Extra arguments go to pytest (e.g. scripts/test.sh -k lugre -x).
#
# Two phases: the tests without timing bounds on two workers (pytest-xdist, one per core; each
# worker has its own ROS domain, ehas_graph.testing), then the ones marked `serial` (realtime
# graphs, timed stops, their own CPU burners) one at a time with nothing of the suite beside
# them. TEST_WORKERS=1 runs everything in one process.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/scripts/setup.sh" &
setup=$!
# The real ros2 CLI's venv (scripts/ros2cli_venv.sh, from ../shared/vendor) builds beside it: both
# are mostly one core of pip, and in a fresh clone the tests that use it waited a minute for it.
ros2cli=
if [ -f "$repo/../shared/vendor/install-ros2cli.sh" ]; then
  ( for _ in $(seq 600); do [ -x "$repo/.venv/bin/python" ] && break; sleep 0.1; done
    bash "$repo/scripts/ros2cli_venv.sh" "$repo/.venv/bin/python" > /dev/null ) &
  ros2cli=$!
fi
status=0
wait "$setup" || status=$?
if [[ -n "$ros2cli" ]] && ! wait "$ros2cli" && (( status == 0 )); then
  echo "scripts/test.sh: the ros2 CLI venv did not build; the tests that use it say why" >&2
fi
if (( status != 0 )); then exit "$status"; fi
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
cd "$repo"
workers="${TEST_WORKERS:-2}"
if ! [[ "$workers" =~ ^[1-9][0-9]*$ ]]; then
  echo "scripts/test.sh: TEST_WORKERS=$workers is not allowed: use a whole number >= 1" >&2
  exit 2
fi
tests=(ehas_ws/src/ehas_graph/test ehas_ws/src/ehas_plant/test
       ehas_ws/src/ehas_fuzzy_controller/test ehas_ws/src/ehas_load_profile/test
       ehas_ws/src/ehas_log/test ehas_ws/src/ehas_pso_tuner/test ehas_ws/src/ehas_bringup/test
       study/test)
# importlib mode: the packages have test files of the same basename.
# --durations: the slowest tests in every log, CI's included, so the time goal can be kept.
pytest=("$repo/.venv/bin/python" -m pytest --import-mode=importlib -p no:cacheprovider
        --durations=15)
if [[ "$workers" == 1 ]]; then
  exec "${pytest[@]}" "${tests[@]}" "$@"
fi
# pytest exits 5 when a phase selects no test (e.g. -k of a serial test only).
status=0
"${pytest[@]}" -n "$workers" --dist loadfile -m 'not serial' "${tests[@]}" "$@" || status=$?
serial=0
"${pytest[@]}" -m serial "${tests[@]}" "$@" || serial=$?
if [[ $status == 5 && $serial == 5 ]]; then exit 5; fi
[[ $status == 5 ]] && status=0
[[ $serial == 5 ]] && serial=0
if (( status != 0 )); then exit "$status"; fi
exit "$serial"

#!/usr/bin/env bash
# Start the node graph (plant, fuzzy_controller, load_profile), each in its own process.
#
#   scripts/run_sim.sh [--mode sim|realtime] [--x0 M] [--ki K] [--kp K] [--ku V]
#                      [--scenario excavator|FILE] [--duration S] [--log-dir DIR]
#                      [--namespace NS] [--episode] [--no-plant] [--pin-cpu CPU|auto|none]
#                      [-p NODE:NAME:=VALUE ...]
#
# Each node's log goes to DIR/<node>.log and to the terminal, prefixed with the node name.
# Ctrl-C (or SIGTERM) stops the controller first (it publishes 0 V), then the load profile and
# the plant, each by its PID; nothing is left behind. With --episode the script resets the graph,
# runs one episode of --duration seconds, prints its result and exits (status 0 if completed).
# --no-plant starts only the controller and the load profile (in realtime mode), for a real
# actuator driver that takes the plant's place (docs/driver.md). --pin-cpu runs the plant and the
# controller on one CPU (taskset). The default, auto, does so in sim mode on the highest CPU
# allowed (if more than one is): the two alternate, and on one CPU each hands over to the other
# without a cross-CPU wake-up (docs/interfaces.md, "Performance"); none never pins.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

usage() { sed -n '2,17p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }

mode=sim x0='' ki='' kp='' ku='' scenario='' duration='' namespace='' episode=0 with_plant=1
pin_cpu=auto
log_dir="$repo/out/run_sim/$(date +%Y%m%d-%H%M%S)"
extra_plant=() extra_controller=() extra_load_profile=()
while [ $# -gt 0 ]; do
  case "$1" in
    --mode) mode="$2"; shift 2 ;;
    --x0) x0="$2"; shift 2 ;;
    --ki) ki="$2"; shift 2 ;;
    --kp) kp="$2"; shift 2 ;;
    --ku) ku="$2"; shift 2 ;;
    --scenario) scenario="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --log-dir) log_dir="$2"; shift 2 ;;
    --namespace) namespace="$2"; shift 2 ;;
    --episode) episode=1; shift ;;
    --no-plant) with_plant=0; shift ;;
    --pin-cpu) pin_cpu="$2"; shift 2 ;;
    -p)
      node="${2%%:*}" assignment="${2#*:}"
      case "$node" in
        plant) extra_plant+=(-p "$assignment") ;;
        fuzzy_controller) extra_controller+=(-p "$assignment") ;;
        load_profile) extra_load_profile+=(-p "$assignment") ;;
        *) echo "run_sim.sh: -p $2: the node must be plant, fuzzy_controller or load_profile" >&2; exit 2 ;;
      esac
      shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "run_sim.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$mode" in sim|realtime) ;; *) echo "run_sim.sh: --mode $mode: use sim or realtime" >&2; exit 2 ;; esac
if [ "$with_plant" = 0 ] && [ "$mode" = sim ]; then
  echo "run_sim.sh: --no-plant needs --mode realtime (a driver runs on the wall clock)" >&2; exit 2
fi

bash "$repo/scripts/setup.sh" >/dev/null
# A parent process from another ROS wheel venv would make our venv skip its library bootstrap.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
export PYTHONUNBUFFERED=1 RCUTILS_LOGGING_BUFFERED_STREAM=0
py="$repo/.venv/bin/python"
src="$repo/ehas_ws/src"
mkdir -p "$log_dir"
if [ "$mode" = sim ]; then sim_time=true; else sim_time=false; fi

real() {  # real OPTION VALUE: the value as a ROS double (an integer literal would be refused)
  if [[ "$2" =~ ^[+-]?[0-9]+$ ]]; then echo "$2.0"
  elif [[ "$2" =~ ^[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?$ ]]; then echo "$2"
  else echo "run_sim.sh: $1 $2: not a number" >&2; return 1
  fi
}
for option in x0 ki kp ku duration; do
  if [ -n "${!option}" ]; then
    printf -v "$option" '%s' "$(real "--${option/x0/x0}" "${!option}")" || exit 2
  fi
done

ros_common=(--ros-args)
if [ -n "$namespace" ]; then
  # /clock is an absolute name: without the remap, copies sharing a ROS domain would each follow
  # every plant's sim clock.
  ros_common+=(-r "__ns:=/${namespace#/}" -r "/clock:=/${namespace#/}/clock")
fi

plant_args=(-p "time_mode:=$mode" -p use_sim_time:=false)
[ -n "$x0" ] && plant_args+=(-p "leakage_opening:=$x0")
[ -n "$duration" ] && plant_args+=(-p "episode_duration:=$duration")
controller_args=(-p "time_mode:=$mode" -p "use_sim_time:=$sim_time")
[ -n "$ki" ] && controller_args+=(-p "error_gain:=$ki")
[ -n "$kp" ] && controller_args+=(-p "error_rate_gain:=$kp")
[ -n "$ku" ] && controller_args+=(-p "output_gain:=$ku")
load_profile_args=(-p "time_mode:=$mode" -p "use_sim_time:=$sim_time")
[ -n "$scenario" ] && load_profile_args+=(-p "scenario:=$scenario")
if [ -n "$duration" ] && [ "$with_plant" = 0 ]; then load_profile_args+=(-p "duration:=$duration"); fi

if [ "$pin_cpu" = auto ]; then
  pin_cpu=''
  if [ "$mode" = sim ]; then
    pin_cpu="$("$py" -c 'from ehas_pso_tuner.testing import lockstep_cpu; c = lockstep_cpu(); print("" if c is None else c)')"
  fi
elif [ "$pin_cpu" = none ]; then
  pin_cpu=''
elif ! [[ "$pin_cpu" =~ ^[0-9]+$ ]] || ! taskset -c "$pin_cpu" true 2>/dev/null; then
  echo "run_sim.sh: --pin-cpu $pin_cpu: use auto, none or a CPU number this machine allows (see nproc)" >&2; exit 2
fi
pin=()
if [ -n "$pin_cpu" ]; then
  pin=(taskset -c "$pin_cpu")
  echo "run_sim.sh: plant and fuzzy_controller on CPU $pin_cpu (--pin-cpu none: any CPU)"
fi

names=() pids=()
start() {  # start NAME PIN MODULE CONFIG ARGS...: python -m MODULE, log to file and terminal
  local name="$1" pinned="$2" module="$3" config="$4"; shift 4
  local log="$log_dir/$name.log" prefix=()
  [ "$pinned" = 1 ] && prefix=(${pin[@]+"${pin[@]}"})
  # setsid: a terminal Ctrl-C reaches only this script, which stops the nodes in order.
  setsid ${prefix[@]+"${prefix[@]}"} "$py" -m "$module" "${ros_common[@]}" --params-file "$config" "$@" \
    > >(tee "$log" | sed -u "s/^/[$name] /") 2>&1 < /dev/null &
  names+=("$name") pids+=("$!")
  echo "run_sim.sh: started $name (pid $!, log $log)"
}

stopping=0
stop_all() {
  [ "$stopping" = 1 ] && return
  stopping=1
  local i pid deadline
  # pids[] is in start order: controller, load profile, plant; stop in that order.
  for i in "${!pids[@]}"; do
    pid="${pids[$i]}"
    kill -0 "$pid" 2>/dev/null || continue
    kill -INT "$pid" 2>/dev/null || true
    deadline=$((SECONDS + 10))
    while kill -0 "$pid" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.1; done
    if kill -0 "$pid" 2>/dev/null; then
      echo "run_sim.sh: ${names[$i]} (pid $pid) did not stop within 10 s; killing it" >&2
      kill -KILL "$pid" 2>/dev/null || true
    fi
    wait "$pid" 2>/dev/null || true
  done
  wait 2>/dev/null || true   # the tee/sed log pipelines end with their node
  echo "run_sim.sh: all nodes stopped (logs in $log_dir)"
}
trap 'stop_all; exit 130' INT
trap 'stop_all; exit 143' TERM
trap 'stop_all' EXIT

start fuzzy_controller 1 ehas_fuzzy_controller.controller_node \
  "$src/ehas_fuzzy_controller/config/fuzzy_controller_node.yaml" \
  "${controller_args[@]}" ${extra_controller[@]+"${extra_controller[@]}"}
start load_profile 0 ehas_load_profile.load_profile_node \
  "$src/ehas_load_profile/config/load_profile_node.yaml" \
  "${load_profile_args[@]}" ${extra_load_profile[@]+"${extra_load_profile[@]}"}
if [ "$with_plant" = 1 ]; then
  start plant 1 ehas_plant.plant_node "$src/ehas_plant/config/plant_node.yaml" \
    "${plant_args[@]}" ${extra_plant[@]+"${extra_plant[@]}"}
fi

if [ "$episode" = 1 ]; then
  set +e
  EHAS_NAMESPACE="$namespace" EHAS_WITH_PLANT="$with_plant" "$py" - <<'EOF'
import os
import sys

import rclpy

from ehas_pso_tuner.errors import GraphError
from ehas_pso_tuner.graph_client import GraphClient

rclpy.init()
node = rclpy.create_node('run_sim_episode')
try:
    client = GraphClient(node, namespace=os.environ['EHAS_NAMESPACE'],
                         with_plant=os.environ['EHAS_WITH_PLANT'] == '1')
    client.wait_for_graph(timeout=60.0)
    result = client.run_episode()
    print(f'run_sim.sh: episode {result.episode} {result.status}: {result.steps} steps, '
          f'ITAE {result.itae:.6g} m s^2' + (f' ({result.reason})' if result.reason else ''))
    status = 0 if result.ok else 1
except GraphError as exc:
    print(f'run_sim.sh: {exc}', file=sys.stderr)
    status = 1
finally:
    node.destroy_node()
    rclpy.try_shutdown()
sys.exit(status)
EOF
  status=$?
  set -e
  exit "$status"
fi
echo "run_sim.sh: graph running in $mode mode; Ctrl-C stops it"
wait "${pids[@]}" || true

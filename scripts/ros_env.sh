# Sourced (not run) by the scripts that start or talk to a ROS graph: keeps the graph on this
# host unless the caller chose otherwise. Jazzy's default discovery range is SUBNET, which makes
# a graph and its writable topics and parameters (valve command, controller gains) reachable from
# every host on the network (docs/security.md).
#
# Precedence: `--discovery localhost|subnet|system_default|off` (removed from the arguments
# before the tool sees them), else ROS_AUTOMATIC_DISCOVERY_RANGE as the caller set it, else
# LOCALHOST.
ros_env_args=()
while (($#)); do
  case "$1" in
    --discovery=*) ros_env_range="${1#--discovery=}" ;;
    --discovery)
      if (($# < 2)); then
        echo "error: --discovery needs a value: use localhost, subnet, system_default or off" >&2
        exit 2
      fi
      ros_env_range="$2"; shift ;;
    *) ros_env_args+=("$1") ;;
  esac
  shift
done
set -- ${ros_env_args[@]+"${ros_env_args[@]}"}
if [[ -n "${ros_env_range+set}" ]]; then
  case "${ros_env_range,,}" in
    localhost|subnet|system_default|off) export ROS_AUTOMATIC_DISCOVERY_RANGE="${ros_env_range^^}" ;;
    *) echo "error: --discovery '$ros_env_range' is not allowed: use localhost, subnet," \
         "system_default or off" >&2
       exit 2 ;;
  esac
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset ros_env_args ros_env_range

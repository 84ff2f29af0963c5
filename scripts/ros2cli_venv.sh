#!/usr/bin/env bash
# The real ROS 2 command line and launch system of the Jazzy release (ros2cli 0.32.2, launch
# 3.4.3, launch_ros 0.26.6), which the PyPI wheels lack, for the tests that drive the project as
# users do: built once by ../shared/vendor/install-ros2cli.sh into
# <venv>/ros2cli-<hash of the vendored archives> (about 1 min the first time, then a check of a
# second or two; one build at a time), and that folder printed.
#
#   scripts/ros2cli_venv.sh VENV_PYTHON    # the project venv's interpreter
#
# Exit status 3 (one line on stderr, nothing on stdout) where ../shared/vendor is absent: a clone
# outside this workspace, whose tests that need these tools skip. scripts/test.sh starts it beside
# setup.sh.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${1:?usage: scripts/ros2cli_venv.sh VENV_PYTHON}"
vendor="$repo/../shared/vendor"
if [ ! -f "$vendor/install-ros2cli.sh" ]; then
  echo "scripts/ros2cli_venv.sh: $vendor/install-ros2cli.sh is absent" >&2
  exit 3
fi
prefix="$("$python" -c 'import sys; print(sys.prefix)')"
base="$("$python" -c 'import os, sys; print(os.path.join(sys.base_prefix, "bin", "python%d.%d" % sys.version_info[:2]))')"
# New archives build a new folder.
digest="$(cd "$vendor" && LC_ALL=C ls ./*.tar.gz | xargs cat | sha256sum | cut -c1-12)"
directory="$prefix/ros2cli-$digest"
exec 9>"$directory.lock"
flock 9
# Its own venv, from the project venv's base interpreter (the launch tests import the project's
# packages from the project venv's site-packages); without a caller's ROS wheel bootstrap
# variables.
if ! env -u _ROS_WHEELS_BOOTSTRAP_COMPLETE -u LD_LIBRARY_PATH \
    bash "$vendor/install-ros2cli.sh" "$directory" "$base" \
    > "$directory.log" 2>&1; then
  echo "scripts/ros2cli_venv.sh: $vendor/install-ros2cli.sh $directory failed:" >&2
  tail -n 40 "$directory.log" >&2
  exit 1
fi
echo "$directory"

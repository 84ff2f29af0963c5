#!/usr/bin/env bash
# Creates .venv at the repository root and installs the pinned requirements and the seven
# ament_python packages (editable). Idempotent: when nothing changed it returns in about a second.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$repo/.venv"
stamp="$venv/.setup-stamp"
# A parent process from another ROS wheel venv would make our venv skip its library bootstrap.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true

supported() {  # prints the interpreter if it is CPython 3.11 or 3.12
  local py="$1"
  command -v "$py" >/dev/null 2>&1 || return 1
  "$py" -c 'import sys; sys.exit(0 if sys.implementation.name == "cpython" and sys.version_info[:2] in ((3, 11), (3, 12)) else 1)' 2>/dev/null || return 1
  command -v "$py"
}

find_python() {
  local cand
  for cand in ${EHAS_PYTHON:-} python3.11 python3.12 python3; do
    [ -n "$cand" ] || continue
    if supported "$cand"; then return 0; fi
  done
  return 1
}

inputs_hash() {  # what the installation depends on: pins, setup files, the installed file names
  { cat "$repo/requirements.txt" "$repo"/ehas_ws/src/*/setup.py "$repo"/ehas_ws/src/*/setup.cfg \
      "$repo"/ehas_ws/src/*/package.xml
    ls "$repo"/ehas_ws/src/*/config "$repo"/ehas_ws/src/*/launch "$repo"/ehas_ws/src/*/resource
  } 2>/dev/null | sha256sum | cut -d' ' -f1
}

# What colcon would install besides the Python code, so that the real `ros2 run`, `ros2 pkg` and
# `ros2 launch` find the packages with AMENT_PREFIX_PATH at the venv: the ament index marker,
# share/<pkg>/package.xml, config/ and launch/. Like colcon's --symlink-install: real directories
# holding a link per file into the source tree (edits apply as with the editable install; a link
# to a whole directory would hide its files from ros2launch, whose os.walk does not follow
# directory links). The executables are already in lib/<pkg>/: pip follows the script_dir of
# each setup.cfg.
install_ament_layout() {
  local pkg src file index="$venv/share/ament_index/resource_index/packages"
  mkdir -p "$index"
  for pkg in "${packages[@]}"; do
    src="$repo/ehas_ws/src/$pkg"
    cp "$src/resource/$pkg" "$index/$pkg"
    rm -rf "$venv/share/$pkg"
    mkdir -p "$venv/share/$pkg"
    ln -s "$src/package.xml" "$venv/share/$pkg/package.xml"
    for dir in config launch; do
      [ -d "$src/$dir" ] || continue
      mkdir -p "$venv/share/$pkg/$dir"
      for file in "$src/$dir"/*; do
        if [ -f "$file" ]; then ln -s "$file" "$venv/share/$pkg/$dir/$(basename "$file")"; fi
      done
    done
  done
}

# numba's cache=True only checks the timestamp of the file that defines a kernel, not of the
# kernels it calls from other modules, so a cached episode kernel can silently run old plant or
# controller code. Drop every numba cache whenever any package source changed.
sources_hash() {
  find "$repo/ehas_ws/src" -name '*.py' -not -path '*/test/*' -print0 | sort -z | xargs -0 cat | sha256sum | cut -d' ' -f1
}
numba_stamp="$repo/ehas_ws/.numba-sources"
sources="$(sources_hash)"
if [ ! -f "$numba_stamp" ] || [ "$(cat "$numba_stamp")" != "$sources" ]; then
  find "$repo/ehas_ws/src" -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
  echo "$sources" > "$numba_stamp"
fi

packages=(ehas_graph ehas_plant ehas_fuzzy_controller ehas_load_profile ehas_log ehas_pso_tuner ehas_bringup)
want="$(inputs_hash)"
# Fast path (every wrapper in scripts/ runs this first): the stamp is written only after the
# environment imported, and the hash covers everything installed, so no interpreter is started.
if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi

if [ ! -x "$venv/bin/python" ] || ! supported "$venv/bin/python" >/dev/null; then
  if ! py="$(find_python)"; then
    echo "setup.sh: no supported Python found. ROS 2 Jazzy wheels exist for CPython 3.11 and 3.12;" >&2
    echo "          install one of them (e.g. python3.11) or point EHAS_PYTHON at its interpreter." >&2
    exit 1
  fi
  echo "setup.sh: creating $venv with $py ($("$py" --version 2>&1))"
  rm -rf "$venv"
  "$py" -m venv "$venv"
fi

pip=("$venv/bin/python" -m pip --disable-pip-version-check)
echo "setup.sh: installing pinned requirements (requirements.txt)"
if ! "${pip[@]}" install -q -r "$repo/requirements.txt"; then
  echo "setup.sh: pip could not install requirements.txt. Check that the package registry (PyPI or" >&2
  echo "          the index in PIP_INDEX_URL) is reachable from this machine, then run this again." >&2
  exit 1
fi
echo "setup.sh: installing the seven packages in editable mode"
for pkg in "${packages[@]}"; do
  # pip adds executables but never removes one a package no longer has (e.g. after a tool moved
  # to another package): lib/<pkg> must list exactly what `ros2 run <pkg>` offers.
  rm -rf "$venv/lib/$pkg"
  "${pip[@]}" install -q --no-deps --no-build-isolation -e "$repo/ehas_ws/src/$pkg"
done
install_ament_layout
"$venv/bin/python" -c 'import rclpy, numba, mcap_ros2, ehas_graph, ehas_plant, ehas_fuzzy_controller, ehas_load_profile, ehas_log, ehas_pso_tuner, ehas_bringup' || { echo "setup.sh: the installed environment does not import; see the errors above" >&2; exit 1; }
echo "$want" > "$stamp"
echo "setup.sh: done ($venv)"

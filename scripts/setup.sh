#!/usr/bin/env bash
# Set up everything the project needs inside the repo, idempotently:
#   .venv/   Python 3.11 venv with the pinned wheels of requirements.txt (ROS 2 Jazzy
#            from PyPI, numpy, scipy, casadi, ..., and mujoco, the optional extra "sim"
#            of setup.py, pinned in the lock like the rest), the interface package
#            bipgait_interfaces built with CMake into it, and this project installed
#            into it (pip install ., so that its ament index and config files land).
#   build/   CMake build folder of bipgait_interfaces, setuptools' build folder, logs.
# Fast on re-run: the pip install of the dependencies runs only when the pins of
# requirements.txt changed, the interface build only when bipgait_interfaces/ (or the
# pins) changed; the project is reinstalled every time. Writes nothing outside the repo but pip's download cache.
# No sudo, nothing to source afterwards. See docs/SETUP.md.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
venv="$repo/.venv"
py="$venv/bin/python"
logs="$repo/build/logs"
mkdir -p "$logs"
start=$SECONDS
# One set-up at a time per repo (several people or test runs may share it).
if command -v flock >/dev/null 2>&1; then
  exec 9>"$repo/build/.setup.lock"
  flock 9
fi

say() { echo "setup: $*"; }
die() { echo "setup: ERROR: $*" >&2; exit 1; }
# run LOGNAME CMD...: run quietly into build/logs/LOGNAME.log, show its end on failure
run() {
  local name="$1"; shift
  if ! "$@" >"$logs/$name.log" 2>&1; then
    echo "setup: ERROR: '$*' failed; last lines of build/logs/$name.log:" >&2
    tail -n 40 "$logs/$name.log" >&2
    exit 1
  fi
}
hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }

# --- 0. tools --------------------------------------------------------------------------
pick_python() {
  local c
  for c in "${BIPGAIT_PYTHON:-}" python3.11 python3; do
    [ -n "$c" ] || continue
    if command -v "$c" >/dev/null 2>&1 &&
       "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
      echo "$c"; return 0
    fi
  done
  return 1
}
for tool in cmake make c++; do
  command -v "$tool" >/dev/null 2>&1 || die "'$tool' not found (the interface build needs cmake, make and a C++ compiler)"
done

# --- 1. venv ---------------------------------------------------------------------------
if [ -x "$py" ] && "$py" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  say "venv .venv exists"
else
  python="$(pick_python)" || die "no Python 3.11 found (the ROS 2 Jazzy wheels are cp311); set BIPGAIT_PYTHON"
  rm -rf "$venv"
  t=$SECONDS
  run venv "$python" -m venv "$venv"
  say "created .venv with $("$py" --version) ($((SECONDS - t)) s)"
fi

# --- 2. pinned dependencies (only when requirements.txt changed) -----------------------
req_stamp="$venv/.bipgait-requirements.sha256"
# the pins only: editing a comment re-runs nothing
req_hash="$(grep -v -E '^[[:space:]]*(#|$)' requirements.txt | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$req_stamp" 2>/dev/null || true)" = "$req_hash" ]; then
  say "dependencies up to date (requirements.txt unchanged)"
else
  t=$SECONDS
  say "installing pinned dependencies (requirements.txt; about 850 MB, first time ~1 min)..."
  rm -f "$req_stamp"
  # --no-compile: Python byte-compiles on first import instead (saves ~30 s of 850 MB)
  run pip-deps "$venv/bin/pip" install --no-input --progress-bar off --no-compile \
    -r requirements.txt
  echo "$req_hash" >"$req_stamp"
  say "dependencies installed ($((SECONDS - t)) s)"
fi

# The ROS wheels' exported CMake files name include folders of the machine that built
# them; point them at this venv's (idempotent, ~0.2 s; see scripts/fix_ros_cmake_paths.py).
run fix-cmake-paths "$py" scripts/fix_ros_cmake_paths.py

# --- 3. bipgait_interfaces (only when its files or the dependencies changed) -----------
ifc_stamp="$venv/.bipgait-interfaces.sha256"
ifc_files=(bipgait_interfaces/CMakeLists.txt bipgait_interfaces/package.xml)
while IFS= read -r f; do ifc_files+=("$f"); done < <(find bipgait_interfaces/srv bipgait_interfaces/action bipgait_interfaces/msg -type f 2>/dev/null | LC_ALL=C sort)
ifc_hash="$( { printf '%s\n' "${ifc_files[@]}"; hash_of "${ifc_files[@]}"; echo "$req_hash"; } | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$ifc_stamp" 2>/dev/null || true)" = "$ifc_hash" ] &&
   "$py" -c 'import bipgait_interfaces.srv, bipgait_interfaces.action' 2>/dev/null; then
  say "bipgait_interfaces up to date"
else
  t=$SECONDS
  say "building bipgait_interfaces with CMake into .venv..."
  rm -f "$ifc_stamp"
  bdir="$repo/build/bipgait_interfaces"
  rm -rf "$bdir"  # a clean build: no stale CMake cache from an older venv
  # AMENT_PREFIX_PATH: rosidl finds its type supports through the ament index (works
  # without it only because the install prefix is the venv). Default build type: -O0
  # compiles the generated C/C++ about a third faster than Release, and only Python
  # uses it.
  run cmake-configure env AMENT_PREFIX_PATH="$venv" cmake -S bipgait_interfaces -B "$bdir" \
    -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
    -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF
  run cmake-build env AMENT_PREFIX_PATH="$venv" cmake --build "$bdir" -j "$(nproc)"
  run cmake-install cmake --install "$bdir"
  run import-interfaces "$py" -c 'from bipgait_interfaces.srv import GetGait; from bipgait_interfaces.action import ComputeGait'
  echo "$ifc_hash" >"$ifc_stamp"
  say "bipgait_interfaces built and installed ($((SECONDS - t)) s)"
fi

# --- 4. this project (always: it changes) ----------------------------------------------
t=$SECONDS
# setuptools builds in the tree (build/lib); clear it so that removed modules do not
# linger in the wheel.
rm -rf build/lib build/bdist.* ./*.egg-info
run pip-project "$venv/bin/pip" install --no-input --progress-bar off --no-deps \
  --no-build-isolation --force-reinstall .
rm -rf ./*.egg-info
for f in bin/bipgait_node bin/bipgait bin/bipgait_sim share/ament_index/resource_index/packages/bipgait_ros \
         share/bipgait_ros/package.xml share/bipgait_ros/config/bipgait_node.yaml; do
  [ -e "$venv/$f" ] || die "installing the project did not create .venv/$f"
done
say "bipgait_ros installed ($((SECONDS - t)) s)"

say "ready in $((SECONDS - start)) s: .venv/bin/bipgait_node, .venv/bin/bipgait, .venv/bin/bipgait_sim, .venv/bin/pytest"

#!/usr/bin/env bash
# Set up everything the project needs inside the repo, idempotently:
#   .venv/   Python 3.11 venv with the pinned wheels of requirements.txt (ROS 2 Jazzy
#            from PyPI, numpy, scipy, casadi, ..., and mujoco, the optional extra "sim"
#            of setup.py, pinned in the lock like the rest), the interface package
#            bipgait_interfaces built with CMake into it, and this project installed
#            into it (pip install ., so that its ament index and config files land).
#   build/   CMake build folders of bipgait_interfaces and (where no tf2_msgs is
#            importable) third_party/tf2_msgs, setuptools' build folder, logs.
#   tools/foxglove/node_modules/   Foxglove's MCAP/ROS 2 libraries (npm ci), for a test.
# Fast on re-run: the pip install of the dependencies runs only when the pins of
# requirements.txt changed, the interface build only when bipgait_interfaces/ (or the
# pins) changed; the project is reinstalled every time. Writes nothing outside the repo but
# pip's and npm's download caches.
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

# --- 3. interface packages, built with CMake/rosidl into the venv ----------------------
# build_interfaces NAME SRC IMPORT: configure, build and install the rosidl package in SRC
# (AMENT_PREFIX_PATH: rosidl finds its type supports through the ament index; works
# without it only because the install prefix is the venv). Default build type: -O0
# compiles the generated C/C++ about a third faster than Release, and only Python uses it.
build_interfaces() {
  local name="$1" src="$2" import="$3" bdir="$repo/build/$1"
  rm -rf "$bdir"  # a clean build: no stale CMake cache from an older venv
  run "$name-configure" env AMENT_PREFIX_PATH="$venv" cmake -S "$src" -B "$bdir" \
    -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
    -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF
  run "$name-build" env AMENT_PREFIX_PATH="$venv" cmake --build "$bdir" -j "$(nproc)"
  run "$name-install" cmake --install "$bdir"
  run "$name-import" "$py" -c "$import"
}
# hash of a package's sources (names and contents) and of the pins it was built against
package_hash() {
  local files=("$1/CMakeLists.txt" "$1/package.xml")
  while IFS= read -r f; do files+=("$f"); done < <(find "$1"/srv "$1"/action "$1"/msg -type f 2>/dev/null | LC_ALL=C sort)
  { printf '%s\n' "${files[@]}"; hash_of "${files[@]}"; echo "$req_hash"; } | sha256sum | cut -d' ' -f1
}

# 3a. tf2_msgs (TFMessage for /tf, /tf_static and the bags): there is no tf2_msgs wheel
# on PyPI, so build its public message definitions (third_party/tf2_msgs) only where
# none is importable; a ROS install's own tf2_msgs (sourced setup) wins.
tf2_stamp="$venv/.bipgait-tf2-msgs.sha256"
tf2_hash="$(package_hash third_party/tf2_msgs)"
tf2_import='from tf2_msgs.msg import TFMessage'
if "$py" -c "$tf2_import" 2>/dev/null &&
   { [ ! -f "$tf2_stamp" ] || [ "$(cat "$tf2_stamp")" = "$tf2_hash" ]; }; then
  if [ -f "$tf2_stamp" ]; then say "tf2_msgs up to date (built from third_party/tf2_msgs)"
  else say "tf2_msgs found (not building third_party/tf2_msgs)"; fi
else
  t=$SECONDS
  say "building tf2_msgs (third_party/tf2_msgs; no tf2_msgs importable) into .venv..."
  rm -f "$tf2_stamp"
  build_interfaces tf2_msgs third_party/tf2_msgs "$tf2_import"
  echo "$tf2_hash" >"$tf2_stamp"
  say "tf2_msgs built and installed ($((SECONDS - t)) s)"
fi

# 3b. bipgait_interfaces (only when its files or the dependencies changed)
ifc_stamp="$venv/.bipgait-interfaces.sha256"
ifc_hash="$(package_hash bipgait_interfaces)"
ifc_import='from bipgait_interfaces.srv import GetGait; from bipgait_interfaces.action import ComputeGait'
if [ "$(cat "$ifc_stamp" 2>/dev/null || true)" = "$ifc_hash" ] &&
   "$py" -c "$ifc_import" 2>/dev/null; then
  say "bipgait_interfaces up to date"
else
  t=$SECONDS
  say "building bipgait_interfaces with CMake into .venv..."
  rm -f "$ifc_stamp"
  build_interfaces bipgait_interfaces bipgait_interfaces "$ifc_import"
  echo "$ifc_hash" >"$ifc_stamp"
  say "bipgait_interfaces built and installed ($((SECONDS - t)) s)"
fi

# --- 3c. Foxglove's TypeScript libraries (only when the npm lock changed) -------------
# test/export/test_foxglove_bag.py decodes the bags with them (tools/foxglove, pinned by
# its package-lock.json, installed into tools/foxglove/node_modules, git-ignored).
fox="$repo/tools/foxglove"
fox_stamp="$fox/node_modules/.bipgait-package-lock.sha256"
fox_hash="$(hash_of "$fox/package.json" "$fox/package-lock.json")"
if ! command -v npm >/dev/null 2>&1; then
  say "npm not found: skipping tools/foxglove (the Foxglove bag test needs Node.js >= 18 and npm)"
elif [ "$(cat "$fox_stamp" 2>/dev/null || true)" = "$fox_hash" ]; then
  say "Foxglove libraries up to date (tools/foxglove)"
else
  t=$SECONDS
  run npm-ci npm ci --prefix "$fox" --no-audit --no-fund
  echo "$fox_hash" >"$fox_stamp"
  say "Foxglove libraries installed with npm ci ($((SECONDS - t)) s)"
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
         share/bipgait_ros/package.xml share/bipgait_ros/config/bipgait_node.yaml \
         share/bipgait_ros/urdf/bip.urdf; do
  [ -e "$venv/$f" ] || die "installing the project did not create .venv/$f"
done
say "bipgait_ros installed ($((SECONDS - t)) s)"

say "ready in $((SECONDS - start)) s: .venv/bin/bipgait_node, .venv/bin/bipgait, .venv/bin/bipgait_sim, .venv/bin/pytest"

#!/usr/bin/env bash
# Idempotent set-up of obb_fabric on a fresh Debian machine (used by both README commands):
#   Debian packages -> .venv (Python 3.11) -> pinned wheels -> patched CMake exports ->
#   obb_fabric_msgs built into the venv -> obb_fabric installed editable.
# Each step is skipped when its stamp says it is done for the current inputs, so a second run
# takes seconds. Set OBB_FABRIC_PYTHON to choose the interpreter (default: python3.11 or python3).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
venv=$root/.venv
stamps=$venv/.obb_fabric
log() { printf '[setup] %s\n' "$*" >&2; }
hash_of() { cat "$@" | sha256sum | cut -c1-16; }
done_for() { [ -f "$stamps/$1" ] && [ "$(cat "$stamps/$1")" = "$2" ]; }
mark() { mkdir -p "$stamps"; echo "$2" > "$stamps/$1"; }

# 1. Debian packages: a C++ toolchain and CMake for the interface build, libusb for open3d.
debs=(cmake g++ make libusb-1.0-0 libgl1 libgomp1)
missing=()
for d in "${debs[@]}"; do dpkg -s "$d" >/dev/null 2>&1 || missing+=("$d"); done
if [ ${#missing[@]} -gt 0 ]; then
  log "installing Debian packages: ${missing[*]}"
  sudo_=""; [ "$(id -u)" -ne 0 ] && sudo_=sudo
  $sudo_ apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# 2. The venv, on Python 3.11 (the ROS 2 Jazzy wheels are cp311).
py=${OBB_FABRIC_PYTHON:-$(command -v python3.11 || command -v python3)}
if [ ! -x "$venv/bin/python" ]; then
  "$py" -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version' \
    || { log "Python 3.11 is required (set OBB_FABRIC_PYTHON)"; exit 1; }
  log "creating $venv"
  "$py" -m venv "$venv"
fi
vpy=$venv/bin/python

# 3. Pinned wheels.
req_hash=$(hash_of requirements/base.txt requirements/constraints.txt)
if ! done_for wheels "$req_hash"; then
  log "installing pinned dependencies (first run: several minutes)"
  # The machine's pip.conf names index folders that may be absent: hide those warnings.
  quiet() { "$@" 2> >(grep -v 'is ignored: it is neither a file nor a directory' >&2); }
  quiet "$vpy" -m pip install -q --upgrade pip wheel setuptools
  quiet "$vpy" -m pip install -q -r requirements/base.txt -c requirements/constraints.txt
  mark wheels "$req_hash"
  rm -f "$stamps/patch" "$stamps/msgs"
fi

# 4. The wheels' CMake exports name the build machine's Python and NumPy include dirs.
if ! done_for patch "$req_hash"; then
  log "patching the wheels' CMake exports"
  "$vpy" "$root/scripts/patch_cmake_exports.py" "$venv"
  mark patch "$req_hash"
fi

# 5a. Standard interfaces no wheel ships (std_msg_defs/README.md), built the same way; skipped
# when the venv already holds one that setup.sh did not build (a wheel of it, one day).
for pkg in tf2_msgs control_msgs; do
  src=std_msg_defs/$pkg
  std_hash=$(hash_of "$src"/CMakeLists.txt "$src"/package.xml "$src"/*/* <<<"$req_hash")
  if [ -d "$venv/share/$pkg" ] && [ ! -f "$stamps/std_$pkg" ]; then continue; fi
  if ! done_for "std_$pkg" "$std_hash" || [ ! -d "$venv/share/$pkg" ]; then
    log "building $pkg"
    export AMENT_PREFIX_PATH=$venv CMAKE_PREFIX_PATH=$venv
    rm -rf "build/$pkg"; mkdir -p build
    { cmake -S "$src" -B "build/$pkg" -DCMAKE_INSTALL_PREFIX="$venv" \
        -DPython3_EXECUTABLE="$vpy" -DBUILD_TESTING=OFF \
      && cmake --build "build/$pkg" -j2 && cmake --install "build/$pkg"; } \
      >"build/$pkg.log" 2>&1 || { log "building $pkg failed:"; tail -40 "build/$pkg.log"; exit 1; }
    mark "std_$pkg" "$std_hash"
  fi
done

# 5b. The interface package, built and installed into the venv prefix.
msg_hash=$(hash_of msg_defs/CMakeLists.txt msg_defs/package.xml msg_defs/*/* <<<"$req_hash")
if ! done_for msgs "$msg_hash" || [ ! -d "$venv/share/obb_fabric_msgs" ]; then
  log "building obb_fabric_msgs"
  export AMENT_PREFIX_PATH=$venv CMAKE_PREFIX_PATH=$venv
  rm -rf build/msg_defs; mkdir -p build
  cmake -S msg_defs -B build/msg_defs -DCMAKE_INSTALL_PREFIX="$venv" \
    -DPython3_EXECUTABLE="$vpy" -DBUILD_TESTING=OFF >build/msg_defs.log 2>&1 \
    || { mkdir -p build; log "cmake configure failed:"; tail -40 build/msg_defs.log; exit 1; }
  cmake --build build/msg_defs -j2 >>build/msg_defs.log 2>&1 \
    || { log "cmake build failed:"; tail -40 build/msg_defs.log; exit 1; }
  cmake --install build/msg_defs >>build/msg_defs.log 2>&1
  mark msgs "$msg_hash"
fi

# 6. obb_fabric itself, editable, with its ament index entries in the venv prefix.
pkg_hash=$(hash_of setup.py setup.cfg package.xml)
if ! done_for package "$pkg_hash"; then
  log "installing obb_fabric (editable)"
  "$vpy" -m pip install -q --no-deps --no-build-isolation -e .
  mkdir -p "$venv/share/ament_index/resource_index/packages" "$venv/share/obb_fabric"
  cp resource/obb_fabric "$venv/share/ament_index/resource_index/packages/obb_fabric"
  mark package "$pkg_hash"
fi
# Link shared data (config, launch, models, bags) so edits in the tree take effect at once.
for d in config launch models bags; do ln -sfn "$root/$d" "$venv/share/obb_fabric/$d"; done
ln -sfn "$root/package.xml" "$venv/share/obb_fabric/package.xml"
log "ready: $venv"

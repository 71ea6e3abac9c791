#!/usr/bin/env bash
# One set-up command (idempotent): virtual environment, pinned dependencies (torch CPU), the ROS 2
# Jazzy wheels, the wheels' CMake path fix, a colcon build of the interfaces (maptr_msgs, and
# tf2_msgs where none is installed) and of maptr_ros itself into the virtual environment, and the
# ros2 command-line tools from ../shared/ros2cli where that folder exists.
#   bash scripts/setup.sh            # uses ./.venv (override with MAPTR_VENV=/path)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${MAPTR_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
cd "$ROOT"

log() { printf '[setup] %s\n' "$*"; }

if [ ! -x "$VENV/bin/python" ]; then
  log "creating virtual environment $VENV"
  "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"

REQ_HASH="$(cat requirements.txt requirements-ros-pypi.txt | sha256sum | cut -d' ' -f1)"
STAMP="$VENV/.maptr_requirements.sha256"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$REQ_HASH" ]; then
  log "installing pinned dependencies (requirements.txt, requirements-ros-pypi.txt)"
  "$VPY" -m pip install -q --upgrade "pip<26"
  "$VPY" -m pip install -q -r requirements.txt -r requirements-ros-pypi.txt
  echo "$REQ_HASH" > "$STAMP"
else
  log "dependencies already installed"
fi

# Fix 1: the message wheels' CMake exports carry include paths of the wheel build container.
PY_INC="$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
NP_INC="$("$VPY" -c 'import numpy; print(numpy.get_include())')"
mapfile -t EXPORTS < <(grep -rl --include='*__rosidl_generator_pyExport.cmake' '/opt/python/' "$VENV/share" 2>/dev/null || true)
if [ "${#EXPORTS[@]}" -gt 0 ]; then
  log "rewriting wheel-build include paths in ${#EXPORTS[@]} CMake export files"
  sed -i -E \
    -e "s#/opt/python/cp[0-9]+-cp[0-9]+/lib/python[0-9.]+/site-packages/numpy/(_core|core)/include#${NP_INC}#g" \
    -e "s#/opt/python/cp[0-9]+-cp[0-9]+/include/python[0-9.]+#${PY_INC}#g" \
    "${EXPORTS[@]}"
fi
# Fix 2: let CMake and the ament index find the venv's prefix.
export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
export PATH="$VENV/bin:$PATH"

mkdir -p "$ROOT/log"
PKGS=(msg_defs/maptr_msgs)
if [ ! -f "$VENV/share/tf2_msgs/package.xml" ] || grep -q 'rebuilt from the upstream' "$VENV/share/tf2_msgs/package.xml"; then
  if ! "$VPY" -c 'import tf2_msgs.msg' 2>/dev/null || grep -q 'rebuilt from the upstream' "$VENV/share/tf2_msgs/package.xml" 2>/dev/null; then
    PKGS+=(msg_defs/tf2_msgs)
  fi
fi
log "colcon build: maptr_ros ${PKGS[*]}"
"$VENV/bin/colcon" --log-base "$ROOT/log" build \
  --base-paths . "${PKGS[@]}" \
  --build-base "$ROOT/build" --install-base "$VENV" --merge-install --symlink-install \
  --event-handlers console_cohesion- status- \
  --cmake-args -DBUILD_TESTING=OFF > "$ROOT/log/colcon_build.txt" 2>&1 \
  || { cat "$ROOT/log/colcon_build.txt"; log "colcon build failed"; exit 1; }

# colcon's symlink (develop) install adds build/maptr_ros to sys.path only through setup.bash;
# the venv route sources nothing, so a .pth file puts the package (and its metadata) on the path.
SITE="$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
echo "$ROOT/build/maptr_ros" > "$SITE/maptr_ros_develop.pth"

# The maptr-* tools also go on the venv's PATH (ros2 run maptr_ros <tool> finds them in lib/).
for exe in "$VENV"/lib/maptr_ros/maptr-*; do
  [ -e "$exe" ] && ln -sf "$exe" "$VENV/bin/$(basename "$exe")"
done

# The real ros2 command-line tools (ros2 launch / param / lifecycle / topic / node / interface /
# run), not on PyPI: installed from ../shared/ros2cli when it is there (test/test_ros2cli.py uses
# them; without them those tests skip). Stamped with the hash of its wheels and install.sh.
ROS2CLI="$ROOT/../shared/ros2cli"
if [ -f "$ROS2CLI/install.sh" ]; then
  CLI_HASH="$(cat "$ROS2CLI/install.sh" "$ROS2CLI"/wheels/*.whl | sha256sum | cut -d' ' -f1)"
  CLI_STAMP="$VENV/.maptr_ros2cli.sha256"
  if [ ! -f "$CLI_STAMP" ] || [ "$(cat "$CLI_STAMP")" != "$CLI_HASH" ] || [ ! -x "$VENV/bin/ros2" ]; then
    log "installing the ros2 command-line tools from $ROS2CLI"
    bash "$ROS2CLI/install.sh" "$VENV" > "$ROOT/log/ros2cli_install.txt" 2>&1 \
      || { cat "$ROOT/log/ros2cli_install.txt"; log "ros2cli install failed"; exit 1; }
    echo "$CLI_HASH" > "$CLI_STAMP"
  else
    log "ros2 command-line tools already installed"
  fi
fi

(cd / && "$VPY" -c 'import rclpy, maptr_msgs.msg, tf2_msgs.msg, torch, maptr_ros, importlib.metadata as m; m.version("maptr_ros")') \
  || { log "import check failed"; exit 1; }
log "ready: source nothing; run tools from $VENV/bin (export AMENT_PREFIX_PATH=$VENV for ament lookups)"

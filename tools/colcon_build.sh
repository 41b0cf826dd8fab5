#!/usr/bin/env bash
# colcon build of every package in src/ and tests/, against the ROS prefix in .venv (Kilted)
# or .venv-jazzy (ELBOW_DISTRO_SUFFIX=-jazzy: the Makefile sets it for ROS_DISTRO=jazzy).
set -eo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
suffix="${ELBOW_DISTRO_SUFFIX:-}"
export VIRTUAL_ENV="$root/.venv$suffix" PATH="$root/.venv$suffix/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV" _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
libs="$VIRTUAL_ENV/lib"
for d in "$VIRTUAL_ENV"/lib/python3.11/site-packages/ros_*.libs; do libs="$libs:$d"; done
export LD_LIBRARY_PATH="$libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
exec colcon --log-base "log$suffix" build --base-paths src tests --build-base "build$suffix" \
  --install-base "install$suffix" --event-handlers console_cohesion- summary+ \
  --cmake-args -DPython3_EXECUTABLE="$VIRTUAL_ENV/bin/python" -DBUILD_TESTING=ON

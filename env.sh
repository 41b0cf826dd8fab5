# Source this file (bash or zsh) to get a working elbow shell on the pip-installed ROS 2 stack:
#   source env.sh                    # Kilted: .venv, install/
#   ROS_DISTRO=jazzy source env.sh   # Jazzy (LTS): .venv-jazzy, install-jazzy/
# It activates the venv (the ROS prefix), adds the colcon-built packages and puts every
# elbow node and tool on PATH. `make setup` (ROS_DISTRO=jazzy make setup) creates them.

if [ -n "${BASH_SOURCE:-}" ]; then _elbow_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
elif [ -n "${ZSH_VERSION:-}" ]; then _elbow_root="$(cd "$(dirname "${(%):-%x}")" && pwd)"
else _elbow_root="$(pwd)"; fi

case "${ELBOW_DISTRO_SUFFIX-unset}:${ROS_DISTRO:-kilted}" in
  unset:jazzy) _elbow_suffix=-jazzy ;;
  unset:*) _elbow_suffix= ;;
  *) _elbow_suffix="$ELBOW_DISTRO_SUFFIX" ;;
esac
if [ ! -x "$_elbow_root/.venv$_elbow_suffix/bin/python" ] || [ ! -f "$_elbow_root/install$_elbow_suffix/local_setup.sh" ]; then
  echo "env.sh: the workspace is not set up yet; run 'make setup' in $_elbow_root first" >&2
  unset _elbow_root _elbow_suffix
  return 1 2>/dev/null || exit 1
fi

export VIRTUAL_ENV="$_elbow_root/.venv$_elbow_suffix"
case ":$PATH:" in *":$VIRTUAL_ENV/bin:"*) ;; *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;; esac

# The ROS wheels' .pth hook would re-exec every Python start to set LD_LIBRARY_PATH;
# setting it here once (and telling the hook so) makes each node start once.
_elbow_site="$VIRTUAL_ENV/lib/python3.11/site-packages"
_elbow_libs="$VIRTUAL_ENV/lib"
for _d in "$_elbow_site"/ros_*.libs; do _elbow_libs="$_elbow_libs:$_d"; done
case ":${LD_LIBRARY_PATH:-}:" in *":$VIRTUAL_ENV/lib:"*) ;;
  *) export LD_LIBRARY_PATH="$_elbow_libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;; esac
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Kilted ignores ROS_LOCALHOST_ONLY: this keeps discovery on this host unless you
# deliberately open it (see README, "Running on the real arm").
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

COLCON_CURRENT_PREFIX="$_elbow_root/install$_elbow_suffix"
. "$_elbow_root/install$_elbow_suffix/local_setup.sh"
unset COLCON_CURRENT_PREFIX

# ros2-run layout: executables live in install/<pkg>/lib/<pkg>; put them on PATH too.
for _d in "$_elbow_root"/install$_elbow_suffix/elbow_*/lib/elbow_*; do
  case ":$PATH:" in *":$_d:"*) ;; *) [ -d "$_d" ] && export PATH="$_d:$PATH" ;; esac
done
# Every process of this shell that joins the graph (elbow's nodes and tools, and any
# ros2 CLI or rosbag) uses the nodes' Fast DDS profile: in LOCALHOST mode a participant
# on Fast DDS's defaults receives over shared memory, and one stopped there (Ctrl-Z on
# an echo) can block the plant's publish() for 1 s at a time (docs/safety.md, Faults).
export FASTDDS_DEFAULT_PROFILES_FILE="${FASTDDS_DEFAULT_PROFILES_FILE:-$_elbow_root/install$_elbow_suffix/elbow_common/share/elbow_common/config/fastdds_profile.xml}"
# Jazzy's Fast DDS 2.14 reads the old name only (Kilted's 3.x warns when it is set)
if [ "$_elbow_suffix" = "-jazzy" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$FASTDDS_DEFAULT_PROFILES_FILE}"
fi
export ELBOW_WORKSPACE="$_elbow_root"
unset _elbow_root _elbow_site _elbow_libs _elbow_suffix _d

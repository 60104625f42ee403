# The workbench's one environment: venv with the ROS 2 wheels, the colcon install, the network rule.
# Source it from bash (`source scripts/ros-env.sh`); safe under `set -euo pipefail` and when sourced twice.
# VS_ENV_NO_INSTALL=1 skips install/setup.bash (used for `colcon build`); VS_VENV overrides the venv.

VS_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VS_VENV="${VS_VENV:-$VS_ROOT/.venv}"
export VS_ROOT VS_VENV

# Network rule: DDS discovery never leaves this host.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$VS_ROOT/log/ros}"

export VIRTUAL_ENV="$VS_VENV"
case ":$PATH:" in *":$VS_VENV/bin:"*) ;; *) export PATH="$VS_VENV/bin:$PATH" ;; esac
# The venv is itself an ament prefix; colcon does not chain it on its own.
export AMENT_PREFIX_PATH="$VS_VENV" CMAKE_PREFIX_PATH="$VS_VENV"

# Do the wheels' .pth bootstrap here (the same LD_LIBRARY_PATH plus its guard), so that every child
# inherits both together and Python is not re-executed at each start. Skipped until the wheels exist.
_vs_libs=("$VS_VENV"/lib/python3.*/site-packages/ros_*.libs)
if [ -d "${_vs_libs[0]:-}" ]; then
  for _vs_dir in "$VS_VENV/lib" "${_vs_libs[@]}"; do
    case ":${LD_LIBRARY_PATH:-}:" in
      *":$_vs_dir:"*) ;;
      *) LD_LIBRARY_PATH="$_vs_dir${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;;
    esac
  done
  export LD_LIBRARY_PATH _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
fi

# install/setup.bash is neither `set -u` nor `set -e` safe: relax both around it, then restore.
if [ -z "${VS_ENV_NO_INSTALL:-}" ] && [ -f "$VS_ROOT/install/setup.bash" ]; then
  _vs_flags="$-"
  set +eu
  # shellcheck disable=SC1091
  . "$VS_ROOT/install/setup.bash"
  case "$_vs_flags" in *e*) set -e ;; esac
  case "$_vs_flags" in *u*) set -u ;; esac
fi
unset _vs_libs _vs_dir _vs_flags

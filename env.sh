# shellcheck shell=bash
# Source me (bash or zsh):  source env.sh
#
# Puts this checkout on the paths: the Python venv (.venv/bin, the ROS 2 Jazzy PyPI wheels,
# an ament prefix of its own) and the colcon install (install/), and keeps DDS discovery on
# this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless you already chose otherwise.
# Run `make setup` (or scripts/setup.sh) first to create .venv and install/.

# The checkout is where this file is (a RPS_CALIB_ROOT left over from sourcing another
# checkout's env.sh must not win); RPS_CALIB_ROOT only for shells that cannot tell.
if [ -n "${BASH_SOURCE[0]:-}" ]; then
  _rps_root=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
elif [ -n "${ZSH_VERSION:-}" ]; then
  # shellcheck disable=SC2296
  _rps_root=$(cd "$(dirname "${(%):-%x}")" && pwd)
elif [ -n "${RPS_CALIB_ROOT:-}" ]; then
  _rps_root=$RPS_CALIB_ROOT
else
  _rps_root=$PWD
fi
export RPS_CALIB_ROOT=$_rps_root

# The venv: its bin/ first on PATH, and its prefix (share/ament_index, share/*/cmake) for
# ament and CMake. Absent on a real ROS install, where /opt/ros/jazzy/setup.bash does this.
if [ -x "$_rps_root/.venv/bin/python" ]; then
  export VIRTUAL_ENV=$_rps_root/.venv
  case ":$PATH:" in
    *":$VIRTUAL_ENV/bin:"*) ;;
    *) export PATH=$VIRTUAL_ENV/bin:$PATH ;;
  esac
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH=$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH} ;;
  esac
fi

# The colcon install of rps_calib and rps_calib_msgs.
if [ -n "${ZSH_VERSION:-}" ] && [ -f "$_rps_root/install/local_setup.zsh" ]; then
  # shellcheck disable=SC1091
  . "$_rps_root/install/local_setup.zsh"
elif [ -n "${BASH_VERSION:-}" ] && [ -f "$_rps_root/install/local_setup.bash" ]; then
  # shellcheck disable=SC1091
  . "$_rps_root/install/local_setup.bash"
elif [ -f "$_rps_root/install/local_setup.sh" ]; then
  # shellcheck disable=SC1091
  COLCON_CURRENT_PREFIX=$_rps_root/install . "$_rps_root/install/local_setup.sh"
fi

# DDS discovery stays on loopback unless the user chose a range.
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}

unset _rps_root

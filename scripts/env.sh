# Source this file (bash) after scripts/bootstrap.sh: venv + ROS 2 wheels prefix + install space.
# Respects an existing /opt/ros/jazzy when TRUSSBOT_USE_SYSTEM_ROS=1 (see README).
_tb_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export TRUSSBOT_ROOT="$_tb_root"
if [ "${TRUSSBOT_USE_SYSTEM_ROS:-0}" = "1" ] && [ -f /opt/ros/jazzy/setup.bash ]; then
  # shellcheck disable=SC1091
  source /opt/ros/jazzy/setup.bash
  [ -f "$_tb_root/.venv/bin/activate" ] && source "$_tb_root/.venv/bin/activate"
else
  # shellcheck disable=SC1091
  source "$_tb_root/.venv/bin/activate"
  # The ROS 2 wheels install their ament/CMake prefix (share/, lib/) into the venv itself.
  export AMENT_PREFIX_PATH="$_tb_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$_tb_root/.venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export LD_LIBRARY_PATH="$_tb_root/.venv/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
fi
if [ -f "$_tb_root/install/local_setup.bash" ]; then
  # shellcheck disable=SC1091
  COLCON_CURRENT_PREFIX="$_tb_root/install" source "$_tb_root/install/local_setup.bash"
fi
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# The project's Fast DDS profile (reliable writers without per-sample ACKNACK and NACK-suppression
# wake-ups; src/truss_util/config/fastdds_admm.xml says why). A profile the user exported wins.
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] && [ -z "${FASTDDS_DEFAULT_PROFILES_FILE:-}" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$_tb_root/src/truss_util/config/fastdds_admm.xml"
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# A private domain per shell unless the user chose one (0..101 are valid with the default ports).
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ( $$ % 90 ) + 10 ))}"
export PYTHONUNBUFFERED=1
# One BLAS thread per process: the stack runs one process per module on few cores, and a threaded
# OpenBLAS made a 150x150 solve 100x slower here (2.6 ms single-threaded vs 210-480 ms).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
unset _tb_root

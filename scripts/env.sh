# Source me: the venv and the colcon install of ros2_ws (`source ros2_ws/install/setup.bash` does the same).
_ll_repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case $- in *u*) _ll_nounset=1 ;; *) _ll_nounset= ;; esac
set +u   # colcon's and venv's scripts read unset variables
# shellcheck disable=SC1091
source "$_ll_repo/.venv/bin/activate"
# shellcheck disable=SC1091
source "$_ll_repo/ros2_ws/install/setup.bash"   # colcon-bash: also the venv's ament index (ll_description hook)
[ -n "$_ll_nounset" ] && set -u
export LL_REPO="$_ll_repo"   # the source tree the developer tools (ll_devtools) work on
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND=Agg
unset _ll_repo _ll_nounset

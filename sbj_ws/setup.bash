# Source in every terminal, as /opt/ros/jazzy/setup.bash:  source sbj_ws/setup.bash
# Gives the shell ROS 2 (system install or the venv's wheels), the fix-up variables the wheels
# need, this workspace's install space and, without ros2cli, the venv's `ros2` command.
# `--no-workspace` leaves the install space out (the build itself uses that).

_sbj_ws=$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)
_sbj_root=$(dirname "$_sbj_ws")

if [ -f /opt/ros/jazzy/setup.bash ]; then
    # shellcheck source=/dev/null
    source /opt/ros/jazzy/setup.bash
fi

if [ -f "$_sbj_root/.venv/bin/activate" ]; then
    VIRTUAL_ENV_DISABLE_PROMPT=${VIRTUAL_ENV_DISABLE_PROMPT:-1}
    # shellcheck source=/dev/null
    source "$_sbj_root/.venv/bin/activate"
else
    echo "sbj_ws/setup.bash: no .venv yet; run 'make setup' in $_sbj_root first" >&2
fi

if [ ! -f /opt/ros/jazzy/setup.bash ] && [ -n "${VIRTUAL_ENV:-}" ]; then
    # The wheels put the ament index under the venv but set no variable (fix-up 1).
    case ":${AMENT_PREFIX_PATH:-}:" in
        *":$VIRTUAL_ENV:"*) ;;
        *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
    esac
    case ":${CMAKE_PREFIX_PATH:-}:" in
        *":$VIRTUAL_ENV:"*) ;;
        *) export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}" ;;
    esac
fi

if [ "${1:-}" != "--no-workspace" ] && [ -f "$_sbj_ws/install/setup.bash" ]; then
    # shellcheck source=/dev/null
    source "$_sbj_ws/install/setup.bash"
fi

# Discovery stays on this host unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

unset _sbj_ws _sbj_root

# Source me (bash or zsh): activates .venv and the ros2_ws overlay.
#   source launch_scripts/env.sh
# Run launch_scripts/setup.sh (or `make setup`) first.
if [ -n "${ZSH_VERSION:-}" ]; then
    _dart_root=${${(%):-%x}:A:h:h}
    _dart_shell=zsh
else
    _dart_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
    _dart_shell=bash
fi
if [ ! -f "$_dart_root/.venv/bin/activate" ] || [ ! -f "$_dart_root/ros2_ws/install/setup.$_dart_shell" ]; then
    echo "env.sh: not set up yet; run: make setup" >&2
    unset _dart_root _dart_shell
    return 1
fi
# shellcheck disable=SC1090,SC1091
. "$_dart_root/.venv/bin/activate"
# shellcheck disable=SC1090
. "$_dart_root/ros2_ws/install/setup.$_dart_shell"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# The graph's Fast DDS profile (a 32 MiB shared-memory segment: camera images fit; see the
# file), unless you have your own.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_dart_root/src/dart_interface/dart_interface/fastdds.xml}"
export DART_TELEOP_ROOT="$_dart_root"
unset _dart_root _dart_shell

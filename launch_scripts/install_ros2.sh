#!/usr/bin/env bash
# Install launch_scripts/ros2 (the minimal ros2: `ros2 run` and inspection verbs) as VENV/bin/ros2, unless a real ros2
# is on PATH (then it is used, and a stand-in of ours is removed) or VENV/bin/ros2 is
# somebody else's. Never overwrites a real ros2.
#   launch_scripts/install_ros2.sh VENV
set -euo pipefail
venv=$(cd "$1" && pwd)
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
marker="dart_teleop minimal ros2"
target=$venv/bin/ros2

# The first ros2 on PATH outside this venv that is not a stand-in of ours (another checkout's
# venv may be on PATH too).
real=""
for candidate in $(type -ap ros2 || true); do
    [ "$(dirname "$candidate")" != "$venv/bin" ] || continue
    ! grep -q "$marker" "$candidate" 2>/dev/null || continue
    real=$candidate
    break
done
if [ -n "$real" ]; then
    if [ -f "$target" ] && grep -q "$marker" "$target"; then
        rm "$target"
    fi
    echo "setup: using the real ros2 at $real"
    exit 0
fi
if [ -e "$target" ] && ! grep -q "$marker" "$target"; then
    echo "setup: keeping $target (not ours)"
    exit 0
fi
shim=$(sed "1s|.*|#!$venv/bin/python|" "$here/ros2")
if [ "$shim" != "$(cat "$target" 2>/dev/null)" ]; then
    printf '%s\n' "$shim" > "$target"
    chmod 755 "$target"
    echo "setup: installed the minimal ros2 ('ros2 run' and the inspection commands) at $target"
fi

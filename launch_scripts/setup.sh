#!/usr/bin/env bash
# Set up everything `make run` and `make test` need, idempotently:
#   1. Debian packages (only those missing): MuJoCo's software EGL rendering.
#   2. .venv (Python 3.11) with the exact pins of requirements.lock.
#   3. A minimal `ros2` (`ros2 run` and inspection verbs) in the venv, unless a real ros2 is on PATH.
#   4. colcon build of src/ into ros2_ws/ (symlink install: Python edits need no rebuild).
# Each step records what it did in a stamp; a second run with nothing changed does no
# network work and takes about a second.
#
#   launch_scripts/setup.sh            set up
#   launch_scripts/setup.sh --relock   reinstall from requirements.in and rewrite the lock
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
venv=$root/.venv
python_version=3.11
# MuJoCo's headless EGL rendering (software), zsh for the test of env.sh under zsh, and
# Chromium for the operator console's browser test (driven by Playwright, no browser download).
debian_packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 zsh chromium)

say() { printf 'setup: %s\n' "$*"; }
hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }
# Run a command with its output in a log, shown only when it fails.
quietly() {
    local log
    log=$(mktemp)
    "$@" >"$log" 2>&1 || { cat "$log"; rm -f "$log"; return 1; }
    rm -f "$log"
}

# --- 1. Debian packages --------------------------------------------------------------
missing=()
for pkg in "${debian_packages[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q 'install ok installed' \
        || missing+=("$pkg")
done
if ((${#missing[@]})); then
    say "installing Debian packages: ${missing[*]}"
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo=sudo
    quietly $sudo apt-get update -qq
    quietly $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
        --no-install-recommends "${missing[@]}"
fi

# --- 2. the virtual environment ----------------------------------------------------
if [ ! -x "$venv/bin/python" ]; then
    python=$(command -v "python$python_version" || true)
    [ -n "$python" ] || { say "python$python_version not found"; exit 1; }
    say "creating $venv with $python"
    "$python" -m venv "$venv"
fi
if [ "${1:-}" = "--relock" ]; then
    say "installing requirements.in and rewriting requirements.lock"
    quietly "$venv/bin/pip" install -q -r requirements.in
    "$venv/bin/python" launch_scripts/freeze_lock.py > requirements.lock
    rm -f "$venv/.lock-stamp"
fi
lock_hash=$(hash_of requirements.lock)
if [ "$(cat "$venv/.lock-stamp" 2>/dev/null)" != "$lock_hash" ]; then
    say "installing requirements.lock into .venv"
    quietly "$venv/bin/pip" install -q --disable-pip-version-check -r requirements.lock
    echo "$lock_hash" > "$venv/.lock-stamp"
fi

# --- 3. ros2 ---------------------------------------------------------------------------
launch_scripts/install_ros2.sh "$venv"

# --- 4. the workspace ------------------------------------------------------------------
# Rebuild when the package set changes (a file added or removed, setup.py, setup.cfg,
# package.xml) or the install is gone; edits to existing modules reach it through symlinks.
src_hash=$( (find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' | sort
    cat src/*/setup.py src/*/setup.cfg src/*/package.xml) | sha256sum | cut -d' ' -f1)
stamp=ros2_ws/install/.src-stamp
if [ "$(cat "$stamp" 2>/dev/null)" != "$src_hash" ]; then
    say "colcon build"
    rm -rf ros2_ws/build ros2_ws/install
    (
        cd ros2_ws
        # colcon calls setup.py through the venv's Python so the scripts' shebangs use it.
        PATH="$venv/bin:$PATH" COLCON_DEFAULTS_FILE="$PWD/colcon_defaults.yaml" \
            "$venv/bin/colcon" --log-base log build >build.log 2>&1 || { cat build.log; exit 1; }
        rm -f build.log
    )
    echo "$src_hash" > "$stamp"
fi
say "ready"

#!/usr/bin/env bash
# A separate virtual environment with LeRobot (and robomimic), to check what
# `ros2 run dart_trainer export` writes with those projects' own readers. LeRobot does not
# co-install with requirements.lock, so it never goes into .venv; tests/test_export.py runs
# this script on demand and then a small reader snippet with the venv's python.
#
#   launch_scripts/lerobot_venv.sh          create (or reuse) the venv; prints its python
#   DART_LEROBOT_VENV=DIR ...               put it elsewhere (default below)
#
# LeRobot 0.4.4 (the newest on PyPI) declares torch<2.11 and torchvision<0.26, and no torch
# below 2.13 lies on this machine's disk (an older one would pull gigabytes of CUDA wheels), so:
# torch pinned like the project's first, then lerobot without its dependencies, then only what
# its dataset reader imports, within LeRobot's own caps but for torch and torchvision. PyPI's
# torchvision is a CUDA build whose C ops do not load beside the CPU torch; LeRobot needs only
# its Python parts (the reader snippet in tests/test_export.py defines two op schemas so that
# the import gets through), and its pyav video decoder needs torchvision.io.VideoReader, which
# torchvision 0.26 dropped: torchvision 0.25.0 (inside LeRobot's cap) goes in without its
# dependencies (it pins torch 2.10). robomimic likewise without its training extras.
# A finished install leaves a stamp; a second run only checks it.
set -euo pipefail

venv=${DART_LEROBOT_VENV:-$HOME/.cache/dart_teleop/lerobot-venv}
torch_pin="torch==2.13.0"
lerobot_pin="lerobot==0.4.4"
robomimic_pin="robomimic==0.3.0"
stamp="$venv/.dart-stamp"
want="$torch_pin $lerobot_pin $robomimic_pin recipe-3"

say() { printf 'lerobot_venv: %s\n' "$*" >&2; }

mkdir -p "$(dirname "$venv")"
exec 9>"$venv.lock"
flock 9  # two tests (or a person and a test) at once: the second waits, then reuses it
if [ "$(cat "$stamp" 2>/dev/null)" = "$want" ] && [ -x "$venv/bin/python" ]; then
    echo "$venv/bin/python"
    exit 0
fi
python=$(command -v python3.11 || command -v python3)
if [ -e "$venv" ]; then
    [ -f "$venv/pyvenv.cfg" ] || { say "$venv exists and is not a venv; not touching it"; exit 1; }
    rm -rf "$venv"  # an unfinished or older install
fi
say "creating $venv (torch, then lerobot, then robomimic; a few minutes)"
start=$(date +%s)
"$python" -m venv "$venv"
pip=("$venv/bin/pip" install -q --disable-pip-version-check)
"${pip[@]}" "$torch_pin"
"${pip[@]}" --no-deps "$lerobot_pin" "$robomimic_pin"
"${pip[@]}" --no-deps torchvision==0.25.0
"${pip[@]}" "$torch_pin" pillow "datasets>=4.0.0,<5.0.0" "huggingface-hub>=0.34.2,<0.36.0" \
    "accelerate>=1.10.0,<2.0.0" "av>=15.0.0,<16.0.0" "pandas>=2.0.0,<3.0.0" \
    "packaging>=24.2,<26.0" "deepdiff>=7.0.1,<9.0.0" "jsonlines>=4.0.0,<5.0.0" "draccus==0.10.0" \
    "einops>=0.8.0,<0.9.0" "termcolor>=2.4.0,<4.0.0" h5py psutil tqdm
echo "$want" > "$stamp"
say "done in $(($(date +%s) - start)) s, $(du -sh "$venv" | cut -f1)"
echo "$venv/bin/python"

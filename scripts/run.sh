#!/usr/bin/env bash
# The main job on a fresh Debian machine: the sim and the console together (era-teleop), ready at
# http://127.0.0.1:8080. Installs the EGL libraries the cameras render with (apt, as root) and the
# package into .venv (pip); arguments go to era-teleop (e.g. `scripts/run.sh --up-delay 1`).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib.sh

# shellcheck disable=SC2046  # one word per package
era_need_debs $(era_python_debs) libegl1 libegl-mesa0 libgl1-mesa-dri
era_venv .venv "-e ."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
exec .venv/bin/era-teleop "$@"

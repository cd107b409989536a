#!/usr/bin/env bash
# Creates .venv (idempotently) with exactly the versions in uv.lock: forcehil with its
# test, mujoco and ros2 extras. Needs only python3 (>= 3.11) and the package registry:
# uv, pinned below, is bootstrapped from python3's pip into .venv-tools/ on the first run.
# `uv sync --locked` fails, and so does this script, when pyproject.toml and uv.lock
# disagree (docs/development.md says how to update the lock).
# FORCEHIL_EXTRAS (space-separated) replaces the default extras.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
UV_VERSION=0.13.15
UV=.venv-tools/bin/uv
if [ ! -x "$UV" ] || [ "$("$UV" --version 2>/dev/null | cut -d' ' -f2)" != "$UV_VERSION" ]; then
  echo "setup: first run: installing uv $UV_VERSION into .venv-tools/ (pip), then the locked dependencies into .venv/ (under a minute)" >&2
  rm -rf .venv-tools
  "$PY" -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
    --root-user-action=ignore --target .venv-tools "uv==$UV_VERSION" 2>&1 | grep -v '^WARNING: Location' >&2 || true
  if [ ! -x "$UV" ]; then
    echo "setup: could not install uv $UV_VERSION with $PY -m pip" >&2
    exit 1
  fi
fi
extras=()
for e in ${FORCEHIL_EXTRAS:-test mujoco ros2}; do extras+=(--extra "$e"); done

# --inexact: the ROS 2 wheels install their Python packages as data files, which uv then
# counts as extraneous distributions (rclpy-7.1.5-py3.11.egg-info, ...): an exact sync
# on an existing .venv removed them all, so every second run of scripts/test.sh lost
# rclpy and every ROS 2 message package (measured: a fresh sync imports rclpy, the next
# one uninstalls them).
# --compile-bytecode: what pip does by default; uv does not. Without it, and with
# PYTHONDONTWRITEBYTECODE=1 (the Dockerfile, these machines), every process compiles
# every module it imports, each time (matplotlib alone: 4.4 s of CPU per run's plots).
"$UV" sync --quiet --locked --inexact --compile-bytecode --python "$PY" "${extras[@]}"

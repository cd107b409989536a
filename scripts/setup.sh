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

"$UV" sync --quiet --locked --python "$PY" "${extras[@]}"

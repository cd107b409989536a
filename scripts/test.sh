#!/usr/bin/env bash
# Sets up .venv (idempotent), installs the system tools two integration tests use
# when it can (root with apt-get: Debian's docker-compose validates the compose file
# offline, iproute2 makes network namespaces), then runs lint (ruff), type checks
# (mypy) and the whole test suite. Without root the tests that need a missing tool
# are skipped, one line each naming it; under CI=true they fail instead.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
need=()
command -v docker-compose >/dev/null 2>&1 || need+=(docker-compose)
command -v ip >/dev/null 2>&1 || need+=(iproute2)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "scripts/test.sh: installing ${need[*]} (apt-get)" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "scripts/test.sh: ${need[*]} missing and not root: the tests that need them skip" >&2
  fi
fi
.venv/bin/ruff check protocol services tests benchmarks
.venv/bin/mypy protocol services
.venv/bin/python -m pytest "$@"

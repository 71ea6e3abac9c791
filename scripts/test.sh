#!/usr/bin/env bash
# README's test command: set-up (idempotent) + the whole test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
VENV="${MAPTR_VENV:-$ROOT/.venv}"
export AMENT_PREFIX_PATH="$VENV"
cd "$ROOT"
# Clean shared-memory segments left by hard-killed DDS processes of earlier runs.
"$VENV/bin/fastdds" shm clean >/dev/null 2>&1 || true
# The whole suite (no arguments) runs on MAPTR_TEST_WORKERS workers (default 2: most tests wait on
# single-threaded child processes), each test file on one worker; with arguments, as given.
if [ "$#" -eq 0 ]; then
  set -- -n "${MAPTR_TEST_WORKERS:-2}" --dist loadfile test
fi
exec "$VENV/bin/python" -m pytest -q -p no:cacheprovider --timeout=300 "$@"

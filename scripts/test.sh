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
exec "$VENV/bin/python" -m pytest -q -p no:cacheprovider --timeout=600 "${@:-test}"

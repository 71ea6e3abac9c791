#!/usr/bin/env bash
# README's demo command: set-up (idempotent), then the end-to-end demo (make a synthetic bag,
# replay it through the node with the default weights, record, score, draw).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
VENV="${MAPTR_VENV:-$ROOT/.venv}"
source "$ROOT/scripts/env.sh"   # AMENT_PREFIX_PATH and PATH of the venv
cd "$ROOT"
exec "$VENV/bin/maptr-demo" "$@"

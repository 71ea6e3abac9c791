# Source me (bash): `source scripts/env.sh`. Puts the venv's tools on PATH and the venv on the
# ament index path (AMENT_PREFIX_PATH), which `ros2 run` / `ros2 launch` and the maptr-* tools
# need on the venv route (a Jazzy workspace sources install/setup.bash instead). Idempotent.
# MAPTR_VENV overrides the venv (default: .venv of this repository), as in scripts/setup.sh.
_maptr_venv="${MAPTR_VENV:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/.venv}"
if [ ! -x "$_maptr_venv/bin/python" ]; then
  echo "scripts/env.sh: no virtual environment at $_maptr_venv (run: bash scripts/setup.sh)" >&2
else
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$_maptr_venv:"*) ;;
    *) export AMENT_PREFIX_PATH="$_maptr_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
  case ":$PATH:" in
    *":$_maptr_venv/bin:"*) ;;
    *) export PATH="$_maptr_venv/bin:$PATH" ;;
  esac
fi
unset _maptr_venv

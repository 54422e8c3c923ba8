#!/usr/bin/env bash
# Quick-start command 1: set up (idempotent), then train with the defaults (GAMFQ on battle).
# Extra arguments are Hydra overrides, e.g. `bash scripts/run.sh env=battle_gathering`;
# `env=predator_prey` trains that task's two-phase recipe (scripts/default_run.py says why).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
PY="${GAMFQ_PYTHON:-$root/.venv/bin/python}"
cd "$root"
exec "$PY" scripts/default_run.py "$@"

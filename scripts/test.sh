#!/usr/bin/env bash
# Quick-start command 2: set up (idempotent), lint, run the default test suite.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
PY="${GAMFQ_PYTHON:-$root/.venv/bin/python}"
cd "$root"
export WANDB_MODE=disabled
"$PY" -m ruff check .
"$PY" -m ruff format --check .
"$PY" -m pytest -q "$@"

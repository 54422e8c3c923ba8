#!/usr/bin/env bash
# Idempotent set-up shared by the quick-start commands: a local .venv with the CPU torch wheel
# installed *before* anything that depends on torch (a bare `torch` requirement would pull a
# multi-GB CUDA build). Bring your own torch: set GAMFQ_SKIP_TORCH=1, or point GAMFQ_PYTHON at an
# interpreter that already has it (then no venv is made).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -n "${GAMFQ_PYTHON:-}" ]]; then
  PY="$GAMFQ_PYTHON"
else
  if [[ ! -x "$root/.venv/bin/python" ]]; then
    python3 -m venv "$root/.venv"
  fi
  PY="$root/.venv/bin/python"
fi
stamp="$root/.setup-stamp"
want="$(cat "$root/pyproject.toml" "$root/scripts/setup.sh" | sha256sum | cut -c1-16) $PY"
if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]] && "$PY" -c "import gamfq_trl, torchrl" 2>/dev/null; then
  exit 0
fi
if [[ "${GAMFQ_SKIP_TORCH:-0}" != "1" ]] && ! "$PY" -c "import torch" 2>/dev/null; then
  "$PY" -m pip install -q "torch==${GAMFQ_TORCH_VERSION:-2.13.0}"
fi
"$PY" -m pip install -q -e "$root[dev]"
echo "$want" > "$stamp"

#!/usr/bin/env bash
# The project's test command: lint, unit/integration tests, then every notebook under papermill.
# Fails (non-zero exit) on any lint error, failed test or failed notebook cell.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck disable=SC1091
source .venv/bin/activate   # papermill's python3 kernel must be this environment's
export MPLBACKEND=Agg PYTHONHASHSEED=0
ruff check ttclab tests benchmarks scripts
python -m pytest -q --durations=15 "$@"
python scripts/run_notebooks.py

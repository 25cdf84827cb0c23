#!/usr/bin/env bash
# Set up (first time) and run the whole test suite, then ruff. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh test
.venv/bin/python -m pytest -q "$@"
.venv/bin/ruff check .
.venv/bin/ruff format --check .

#!/usr/bin/env bash
# Create .venv beside the checkout and install archipel into it (editable), with extras.
# Usage: scripts/setup.sh [EXTRAS]   e.g. scripts/setup.sh test   or   scripts/setup.sh test,bench
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
extras=${1:-}
spec="."
[ -n "$extras" ] && spec=".[$extras]"
stamp=".venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)-${extras:-none}"
if [ ! -e "$stamp" ]; then
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e "$spec"
    touch "$stamp"
fi
# The browser tests drive Debian's chromium (Playwright's own browser download is not used).
if [[ ",$extras," == *",test,"* ]] && ! command -v chromium >/dev/null \
    && command -v apt-get >/dev/null && [ "$(id -u)" -eq 0 ]; then
    scripts/install-chromium.sh
fi

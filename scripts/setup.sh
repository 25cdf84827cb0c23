#!/usr/bin/env bash
# Create .venv beside the checkout and install archipel into it (editable), with extras.
# Usage: scripts/setup.sh [EXTRAS]   e.g. scripts/setup.sh test   or   scripts/setup.sh test,bench
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $("$PY" --version 2>&1)" >&2
    "$PY" -m venv .venv
fi
extras=${1:-}
spec="."
[ -n "$extras" ] && spec=".[$extras]"
stamp=".venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)-${extras:-none}"
if [ ! -e "$stamp" ]; then
    echo "setup: installing archipel${extras:+ with $extras} and its dependencies into .venv" \
        "(pip, from PyPI; about 20 s on a quiet machine)" >&2
    # PYTHONWARNINGS: no setuptools notice about editable installs in the middle of it
    PYTHONWARNINGS=ignore .venv/bin/python -m pip install -q --upgrade pip
    PYTHONWARNINGS=ignore .venv/bin/python -m pip install -q -e "$spec"
    touch "$stamp"
    echo "setup: done; .venv/bin/archipel is installed" >&2
fi
# The browser tests drive Debian's chromium (Playwright's own browser download is not used).
if [[ ",$extras," == *",test,"* ]] && ! command -v chromium >/dev/null \
    && command -v apt-get >/dev/null && [ "$(id -u)" -eq 0 ]; then
    scripts/install-chromium.sh
fi

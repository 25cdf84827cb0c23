#!/usr/bin/env bash
# Set up (first time) and run the main job: the paper scenario with its defaults.
# Results and pictures go to results/paper/. Extra arguments are passed to `archipel solve`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec .venv/bin/archipel solve scenarios/paper.toml --out results/paper "$@"

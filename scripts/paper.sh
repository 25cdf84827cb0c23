#!/usr/bin/env bash
# Set up (first time) and run the main job: the paper scenario on the embedded local default
# (a coordinator and 2 island processes over Zenoh on loopback; nothing else to start).
# Results and pictures go to results/paper/. Extra arguments are passed to `archipel run`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec .venv/bin/archipel run scenarios/paper.toml --out results/paper "$@"

#!/usr/bin/env bash
# Set up (first time) and run the main job: the paper scenario on the embedded local default
# (a coordinator and 2 island processes over Zenoh on loopback; nothing else to start).
# Results and pictures go to results/paper/, replacing those of an earlier run of this script
# (--force: `archipel run` refuses to overwrite a finished run's folder without it). Extra
# arguments are passed to `archipel run`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
echo "paper.sh: archipel run scenarios/paper.toml --out results/paper --force $*" >&2
echo "paper.sh: --force replaces the results of an earlier run in results/paper/" >&2
exec .venv/bin/archipel run scenarios/paper.toml --out results/paper --force "$@"

#!/usr/bin/env bash
# Install Debian's chromium (headless browser of the view's browser tests), as root.
set -euo pipefail
command -v chromium >/dev/null && exit 0
export DEBIAN_FRONTEND=noninteractive
log=$(mktemp)
apt=(apt-get install -y -q --no-install-recommends chromium)
if ! "${apt[@]}" >"$log" 2>&1; then
    # stale package lists on a fresh machine: refresh once and retry
    apt-get update -q >>"$log" 2>&1 || true
    if ! "${apt[@]}" >>"$log" 2>&1; then
        tail -n 20 "$log" >&2
        rm -f "$log"
        echo "install-chromium: apt-get install chromium failed" >&2
        exit 1
    fi
fi
rm -f "$log"
echo "installed chromium: $(chromium --version 2>/dev/null)"

#!/usr/bin/env bash
# ExecStart of archipel-coordinator.service: the coordinator of run ARCHIPEL_RUN, a client
# of ARCHIPEL_ROUTER, with its results and bus log in ARCHIPEL_OUT. When ARCHIPEL_OUT
# already holds a bus log (the coordinator crashed, or was stopped, and is started again)
# it continues that run from the newest log (`archipel coordinator --resume`) instead of
# starting another. Settings come from the environment (/etc/archipel/archipel.env).
set -euo pipefail
: "${ARCHIPEL_RUN:?}" "${ARCHIPEL_ROUTER:?}" "${ARCHIPEL_OUT:?}" "${ARCHIPEL_ISLANDS:?}"
read -r -a extra <<<"${ARCHIPEL_COORDINATOR_ARGS:-}"
# the newest log: bus.mcap, then bus.1.mcap, bus.2.mcap, ... (each resume writes the next)
log=""
if [[ -e $ARCHIPEL_OUT/bus.mcap ]]; then
    log=$ARCHIPEL_OUT/bus.mcap
    n=1
    while [[ -e $ARCHIPEL_OUT/bus.$n.mcap ]]; do
        log=$ARCHIPEL_OUT/bus.$n.mcap
        n=$((n + 1))
    done
fi
if [[ -n $log ]]; then
    exec archipel coordinator --resume "$log" --out "$ARCHIPEL_OUT" --mode client \
        --connect "$ARCHIPEL_ROUTER" --quiet "${extra[@]}"
fi
read -r -a problem <<<"${ARCHIPEL_SCENARIO:?}"
exec archipel coordinator "${problem[@]}" --run "$ARCHIPEL_RUN" --islands "$ARCHIPEL_ISLANDS" \
    --out "$ARCHIPEL_OUT" --mode client --connect "$ARCHIPEL_ROUTER" --quiet "${extra[@]}"

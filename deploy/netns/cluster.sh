#!/usr/bin/env bash
# A test cluster of N "hosts" on one Linux machine: network namespaces P-h1..P-hN, each with
# a veth (eth0, 10.77.0.<i>/24) plugged into a bridge that lives in its own namespace P-br,
# so nothing is added to the root network namespace. Needs root (or CAP_NET_ADMIN).
#
#   cluster.sh up N [--prefix P] [--subnet A.B.C]   build (idempotent: adds what is missing)
#   cluster.sh down [--prefix P]                    kill what runs inside, remove everything
#   cluster.sh cut HOST [--prefix P]                unplug HOST from the bridge (link down)
#   cluster.sh heal HOST [--prefix P]               plug it back in
#   cluster.sh exec HOST [--prefix P] CMD...        run CMD inside HOST (ip netns exec)
#   cluster.sh list [--prefix P]                    hosts, addresses and link states
#
# HOST is 2, h2 or P-h2. The default prefix is "arc". cut and heal are safe to repeat.
set -euo pipefail

PREFIX=arc
SUBNET=10.77.0

usage() {
    sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
}

die() {
    echo "cluster.sh: $*" >&2
    exit 2
}

# host_index HOST -> the number i of P-hi
host_index() {
    local h=$1
    h=${h#"$PREFIX"-}
    h=${h#h}
    [[ $h =~ ^[0-9]+$ && $h -ge 1 ]] || die "bad host '$1' (want 2, h2 or $PREFIX-h2)"
    ns_exists "$PREFIX-h$h" || die "no host $PREFIX-h$h (is the cluster up?)"
    echo "$h"
}

ns_exists() {
    ip netns list | awk '{print $1}' | grep -qx -- "$1"
}

hosts() {
    ip netns list | awk '{print $1}' | grep -E "^${PREFIX}-h[0-9]+$" | sort -t h -k2 -n || true
}

cmd_up() {
    local n=$1 i ns
    [[ $n =~ ^[0-9]+$ && $n -ge 1 && $n -le 250 ]] || die "N must be 1..250, got '$n'"
    ns_exists "$PREFIX-br" || ip netns add "$PREFIX-br"
    ip -n "$PREFIX-br" link set lo up
    ip -n "$PREFIX-br" link show br0 >/dev/null 2>&1 ||
        ip -n "$PREFIX-br" link add br0 type bridge
    ip -n "$PREFIX-br" link set br0 up
    for ((i = 1; i <= n; i++)); do
        ns=$PREFIX-h$i
        ns_exists "$ns" || ip netns add "$ns"
        if ! ip -n "$ns" link show eth0 >/dev/null 2>&1; then
            ip -n "$PREFIX-br" link del "p$i" >/dev/null 2>&1 || true
            ip -n "$PREFIX-br" link add "p$i" type veth peer name eth0 netns "$ns"
        fi
        ip -n "$PREFIX-br" link set "p$i" master br0 up
        ip -n "$ns" addr replace "$SUBNET.$i/24" dev eth0
        ip -n "$ns" link set lo up
        ip -n "$ns" link set eth0 up
    done
    cmd_list
}

cmd_down() {
    local ns pids
    for ns in $(hosts) "$PREFIX-br"; do
        ns_exists "$ns" || continue
        pids=$(ip netns pids "$ns" || true)
        if [[ -n $pids ]]; then
            # shellcheck disable=SC2086 # one pid per word
            kill -TERM $pids 2>/dev/null || true
            sleep 1
            pids=$(ip netns pids "$ns" || true)
            # shellcheck disable=SC2086
            [[ -z $pids ]] || kill -KILL $pids 2>/dev/null || true
        fi
        ip netns del "$ns"
    done
}

cmd_link() {
    local i
    i=$(host_index "$2")
    ip -n "$PREFIX-br" link set "p$i" "$1"
}

cmd_list() {
    local ns i state
    for ns in $(hosts); do
        i=${ns##*-h}
        state=$(ip -n "$PREFIX-br" -o link show "p$i" 2>/dev/null | grep -o 'state [A-Z]*' || true)
        echo "$ns $SUBNET.$i ${state#state }"
    done
}

[[ $# -ge 1 ]] || usage
cmd=$1
shift
args=()
while [[ $# -gt 0 ]]; do
    case $1 in
    --prefix)
        PREFIX=${2:?--prefix needs a value}
        shift 2
        ;;
    --subnet)
        SUBNET=${2:?--subnet needs a value}
        shift 2
        ;;
    --)
        shift
        args+=("$@")
        break
        ;;
    *)
        if [[ $cmd == exec && ${#args[@]} -ge 1 ]]; then
            args+=("$@") # the command and its own options, verbatim
            break
        fi
        args+=("$1")
        shift
        ;;
    esac
done
[[ $PREFIX =~ ^[A-Za-z0-9_]+$ ]] || die "--prefix: letters, digits and _ only, got '$PREFIX'"
[[ $(id -u) -eq 0 ]] || die "needs root (network namespaces)"

case $cmd in
up)
    [[ ${#args[@]} -eq 1 ]] || usage
    cmd_up "${args[0]}"
    ;;
down) cmd_down ;;
cut | heal)
    [[ ${#args[@]} -eq 1 ]] || usage
    if [[ $cmd == cut ]]; then cmd_link down "${args[0]}"; else cmd_link up "${args[0]}"; fi
    ;;
exec)
    [[ ${#args[@]} -ge 2 ]] || usage
    i=$(host_index "${args[0]}")
    exec ip netns exec "$PREFIX-h$i" "${args[@]:1}"
    ;;
list) cmd_list ;;
-h | --help | help) usage ;;
*) usage ;;
esac

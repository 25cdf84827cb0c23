#!/usr/bin/env bash
# A throw-away multi-node Slurm cluster on this machine: network-namespace hosts
# (deploy/netns/cluster.sh), slurmctld on the first, slurmd on each of the others, each host
# with its own name (its own UTS namespace and /etc/hosts), address and daemon files; one
# munged with its own key authenticates them all. Installs Debian's slurm-wlm and munge if
# missing. No systemd, no cgroups.
#
# Usage (as root):
#   multi-node.sh up [--nodes N] [--cpus C] [--prefix P] [--subnet A.B.C] [--dir D]
#   multi-node.sh exec [--prefix P] [--dir D] CMD...
#   multi-node.sh down [--prefix P] [--dir D]
#
#   up    hosts P-h1 (A.B.C.1, slurmctld) and P-h2..P-h<N+1> (A.B.C.2.., slurmd, the nodes
#         of partition "debug", C CPUs each), state, spool, logs and slurm.conf under D;
#         waits until every node is idle. An up that fails leaves nothing running.
#   exec  runs CMD on the controller host P-h1 with SLURM_CONF set, as on a login node:
#         sbatch, squeue, sinfo, scontrol, scancel.
#   down  cancels the jobs, stops the daemons, removes the hosts, their /etc/netns/P-h*
#         folders and D; does nothing when no cluster is up under D.
# Defaults: N 4, C 16 (more than this machine has: slurmd takes the configured CPUs,
# SlurmdParameters=config_overrides), P asl, A.B.C 10.79.0, D /tmp/archipel-slurm-P.
# Every directory above D must be searchable by all (munged checks its socket's path).
set -euo pipefail

usage() {
    sed -n '8,11p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}

[ $# -ge 1 ] || usage
action=$1
shift
nodes=4 cpus=16 prefix=asl subnet=10.79.0 dir="" cmd=()
while [ $# -gt 0 ]; do
    case $1 in
        --nodes | --cpus | --prefix | --subnet | --dir)
            [ $# -ge 2 ] || usage
            declare "${1#--}=$2"
            shift 2
            ;;
        --) shift; cmd=("$@"); break ;;
        -*) usage ;;
        *) [ "$action" = exec ] || usage; cmd=("$@"); break ;;
    esac
done
[[ $nodes =~ ^[1-9][0-9]?$ ]] || usage
[[ $cpus =~ ^[1-9][0-9]*$ ]] || usage
[[ $prefix =~ ^[A-Za-z0-9_]+$ ]] || usage
dir=$(realpath -m "${dir:-/tmp/archipel-slurm-$prefix}")
marker=$dir/.archipel-multi-node
conf=$dir/slurm.conf
ctl=$prefix-h1
netns=(bash "$(dirname "$0")/../netns/cluster.sh")
export SLURM_CONF=$conf

script=multi-node
# shellcheck source=deploy/slurm/common.sh
. "$(dirname "$0")/common.sh"

# The hosts of this cluster that exist (namespaces P-h<i>).
hosts() { ip netns list | awk '{ print $1 }' | grep -E "^${prefix}-h[0-9]+$" || true; }

# Run "$@" as the daemon of host $1: in its network namespace, with a UTS namespace of its
# own named after it and a mount namespace in which its /etc/netns/<host>/hosts is
# /etc/hosts. (Not `ip netns exec`: that mounts a new /sys, without the cgroup file
# systems slurmd looks for.)
on_host() {
    local host=$1
    shift
    nsenter --net="/run/netns/$host" unshare --uts --mount --propagation private \
        sh -c 'hostname "$0" && mount --bind "/etc/netns/$0/hosts" /etc/hosts && exec "$@"' \
        "$host" "$@"
}

write_conf() {
    local i mem
    # each node gets a share of the memory (nothing enforces it: no cgroups)
    mem=$(($(awk '/^MemTotal/ { print int($2 / 1024) }' /proc/meminfo) / (nodes + 1)))
    {
        cat <<EOF
# written by deploy/slurm/multi-node.sh
ClusterName=$prefix
SlurmctldHost=$ctl($subnet.1)
$(common_conf)
SlurmdSpoolDir=$dir/spool/%n
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd-%n.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd-%n.log
# the nodes share this machine's cores: take each node's CPUs from here, not from slurmd
SlurmdParameters=config_overrides
EOF
        for ((i = 2; i <= nodes + 1; i++)); do
            echo "NodeName=$prefix-h$i NodeAddr=$subnet.$i CPUs=$cpus RealMemory=$mem State=UNKNOWN"
        done
        echo "PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP"
    } >"$conf"
}

# /etc/netns/<host>/hosts for every host: each one resolves every host's name.
write_hosts() {
    local i
    for ((i = 1; i <= nodes + 1; i++)); do
        mkdir -p "/etc/netns/$prefix-h$i"
        {
            echo "127.0.0.1 localhost"
            for ((j = 1; j <= nodes + 1; j++)); do
                echo "$subnet.$j $prefix-h$j"
            done
        } >"/etc/netns/$prefix-h$i/hosts"
    done
}

idle_nodes() {
    ip netns exec "$ctl" sinfo --noheader --Node --format=%T 2>/dev/null | grep -cx idle || true
}

up() {
    [ "$(id -u)" -eq 0 ] || die "needs root"
    [ -z "$(hosts)" ] || die "hosts $prefix-h* exist already (run: $0 down --prefix $prefix)"
    claim_dir
    local t0 i
    t0=$(now)
    "${netns[@]}" up $((nodes + 1)) --prefix "$prefix" --subnet "$subnet" >/dev/null
    write_hosts
    mkdir -p "$dir/state" "$dir/spool" "$dir/run" "$dir/log"
    start_munged "$dir/munge"
    write_conf
    on_host "$ctl" slurmctld -f "$conf"
    for ((i = 2; i <= nodes + 1; i++)); do
        mkdir -p "$dir/spool/$prefix-h$i"
        on_host "$prefix-h$i" slurmd -f "$conf" -N "$prefix-h$i"
    done
    local idle=0 deadline=$((SECONDS + 90))
    until [ "$idle" -eq "$nodes" ]; do
        if [ "$SECONDS" -ge "$deadline" ]; then
            tail -n 20 "$dir"/log/*.log >&2 || true
            die "$idle of $nodes nodes idle after 90 s"
        fi
        sleep 0.2
        idle=$(idle_nodes)
    done
    trap - EXIT
    say "cluster up in $(since "$t0") s: slurmctld on $ctl ($subnet.1), nodes" \
        "$prefix-h[2-$((nodes + 1))] ($subnet.2-$((nodes + 1))), $cpus CPUs each;" \
        "SLURM_CONF=$conf"
}

down() {
    [ -e "$marker" ] || return 0
    if alive "$dir/run/slurmctld.pid"; then
        cancel_jobs ip netns exec "$ctl"
    fi
    stop_daemons "$dir"/run/slurmd-*.pid "$dir/run/slurmctld.pid"
    "${netns[@]}" down --prefix "$prefix" # kills whatever still runs on the hosts
    rm -rf /etc/netns/"$prefix"-h*
    stop_munged_and_remove_dir
}

case $action in
    up) up ;;
    down) down ;;
    exec)
        [ ${#cmd[@]} -gt 0 ] || usage
        [ -e "$marker" ] || die "no cluster up in $dir"
        exec ip netns exec "$ctl" "${cmd[@]}"
        ;;
    *) usage ;;
esac

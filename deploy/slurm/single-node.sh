#!/usr/bin/env bash
# A throw-away single-node Slurm cluster on this machine (for tests and trying the batch
# script): installs Debian's slurm-wlm and munge if missing, then starts munged, slurmctld
# and slurmd by hand (no systemd, no cgroups) with everything under one directory.
#
# Usage: deploy/slurm/single-node.sh up|down [--dir D]     (as root; D: /tmp/archipel-slurm)
#   up    install if needed, write D/slurm.conf, start the daemons, wait until the node is
#         idle; then `export SLURM_CONF=D/slurm.conf` and use sinfo, sbatch, srun, squeue.
#         D must not exist or be empty. An up that fails leaves nothing running and no D.
#   down  cancel the jobs, stop the daemons and remove D (nothing is left running); does
#         nothing when no cluster is up in D.
# Every directory above D must be searchable by all (munged checks its socket's path).
set -euo pipefail

usage() {
    echo "usage: $0 up|down [--dir D]" >&2
    exit 2
}

[ $# -ge 1 ] || usage
action=$1
shift
dir=/tmp/archipel-slurm
while [ $# -gt 0 ]; do
    case $1 in
        --dir) [ $# -ge 2 ] || usage; dir=$2; shift 2 ;;
        --dir=*) dir=${1#--dir=}; shift ;;
        *) usage ;;
    esac
done
dir=$(realpath -m "$dir")
marker=$dir/.archipel-single-node
conf=$dir/slurm.conf
export SLURM_CONF=$conf

script=single-node
# shellcheck source=deploy/slurm/common.sh
. "$(dirname "$0")/common.sh"

write_conf() {
    local host node
    host=$(hostname -s)
    # slurmd's own view of the machine (CPUs, sockets, cores, threads, RealMemory in MiB),
    # so the node never drains for "fewer resources than configured".
    node=$(slurmd -C | head -n 1)
    [[ $node == NodeName=* ]] || die "slurmd -C printed no node line: $node"
    cat >"$conf" <<EOF
# written by deploy/slurm/single-node.sh
ClusterName=archipel
SlurmctldHost=$host
$(common_conf)
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
$node State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
}

up() {
    [ "$(id -u)" -eq 0 ] || die "needs root"
    if alive "$dir/slurmctld.pid" || alive "$dir/slurmd.pid" || alive "$dir/munge/munged.pid"; then
        die "a cluster is already up in $dir (run: $0 down --dir $dir)"
    fi
    claim_dir
    local t0
    t0=$(now)
    mkdir -p "$dir/state" "$dir/spool" "$dir/log"
    start_munged "$dir/munge"
    write_conf
    slurmctld -f "$conf"
    slurmd -f "$conf"
    local state="" deadline=$((SECONDS + 60))
    until [ "$state" = idle ]; do
        if [ "$SECONDS" -ge "$deadline" ]; then
            tail -n 20 "$dir/log/slurmctld.log" "$dir/log/slurmd.log" >&2 || true
            die "the node did not become idle within 60 s (state: ${state:-none})"
        fi
        sleep 0.2
        state=$(sinfo --noheader --Node --format=%T 2>/dev/null | head -n 1 || true)
    done
    trap - EXIT
    say "cluster up in $(since "$t0") s: export SLURM_CONF=$conf"
}

down() {
    [ -e "$marker" ] || return 0
    if alive "$dir/slurmctld.pid" && alive "$dir/slurmd.pid"; then
        cancel_jobs
    fi
    stop_daemons "$dir/slurmd.pid" "$dir/slurmctld.pid"
    stop_munged_and_remove_dir
}

case $action in
    up) up ;;
    down) down ;;
    *) usage ;;
esac

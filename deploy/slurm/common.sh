# shellcheck shell=bash
# What single-node.sh and multi-node.sh share: messages, claiming the cluster's directory,
# installing Debian's slurm-wlm and munge, the slurm.conf lines of a cluster without
# systemd or cgroups, and starting and stopping daemons by their pid files. Sourced; the
# caller sets $script (its name in messages), $dir (the cluster's directory, where the apt
# log goes) and $marker, and defines down.

say() { echo "$script: $*"; }
die() {
    echo "$script: $*" >&2
    exit 1
}

now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# Is process $1 running? (A daemon that ended stays a zombie until init reaps it.)
running() { [ -r "/proc/$1/stat" ] && [[ $(<"/proc/$1/stat") != *") Z "* ]]; }

# Is the daemon whose pid file is $1 running?
alive() { [ -s "$1" ] && running "$(cat "$1")"; }

install_packages() {
    local t0 log=$dir/apt.log
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null \
        && command -v sbatch >/dev/null && command -v munged >/dev/null \
        && command -v mungekey >/dev/null; then
        return
    fi
    command -v apt-get >/dev/null || die "slurm-wlm and munge are not installed and there is no apt-get"
    t0=$(now)
    export DEBIAN_FRONTEND=noninteractive
    local apt=(apt-get install -y -q --no-install-recommends slurm-wlm munge) rc=0
    # man-db's trigger (re-indexing every manual page) is half of the install time: switch
    # it off for this install as man-db provides (its auto-update flag file), then back on.
    local mandb=/var/lib/man-db/auto-update mandb_off=false
    if [ -e "$mandb" ]; then
        rm -f "$mandb"
        mandb_off=true
    fi
    if ! "${apt[@]}" >"$log" 2>&1; then
        # stale package lists on a fresh machine: refresh once and retry
        apt-get update -q >>"$log" 2>&1 || true
        "${apt[@]}" >>"$log" 2>&1 || rc=$?
    fi
    if $mandb_off; then
        touch "$mandb"
    fi
    if [ "$rc" -ne 0 ]; then
        tail -n 20 "$log" >&2
        die "apt-get install failed (exit $rc)"
    fi
    say "installed slurm-wlm and munge in $(since "$t0") s"
}

# Make $dir the cluster's (refused when it holds anything else), bring it down again if up
# fails from here on (the caller clears the EXIT trap once up), and install the packages.
claim_dir() {
    if [ -d "$dir" ] && [ ! -e "$marker" ] && [ -n "$(ls -A "$dir")" ]; then
        die "$dir is not empty (down would remove it)"
    fi
    trap down EXIT # a failed start leaves nothing behind
    mkdir -p "$dir"
    chmod 755 "$dir"
    touch "$marker"
    install_packages
}

# The slurm.conf lines both clusters share: root, munge's socket under $dir, the state
# folder, and no systemd and no cgroup delegation (processes tracked through /proc).
common_conf() {
    cat <<EOF
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge/munge.socket
StateSaveLocation=$dir/state
# no systemd and no cgroup delegation here: track processes through /proc, bind nothing
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
EOF
}

# The end of down: munged stopped last (the slurm daemons use it until they end), then
# $dir removed.
stop_munged_and_remove_dir() {
    stop_daemons "$dir/munge/munged.pid"
    rm -rf "$dir"
    say "cluster down, $dir removed"
}

# munged with its own key, socket, pid, log and seed files under $1.
start_munged() {
    mkdir -p "$1"
    chmod 755 "$1"
    mungekey --create --force --keyfile="$1/munge.key"
    munged --socket="$1/munge.socket" --key-file="$1/munge.key" --pid-file="$1/munged.pid" \
        --log-file="$1/munged.log" --seed-file="$1/munged.seed"
}

# Send TERM to the daemons in the pid files "$@", wait until they are gone (KILL after 10 s).
stop_daemons() {
    local f pid pids=() deadline=$((SECONDS + 10))
    for f in "$@"; do
        if alive "$f"; then
            pids+=("$(cat "$f")")
        fi
    done
    [ ${#pids[@]} -gt 0 ] || return 0
    kill "${pids[@]}" 2>/dev/null || true
    for pid in "${pids[@]}"; do
        while running "$pid" && [ "$SECONDS" -lt "$deadline" ]; do
            sleep 0.05
        done
        if running "$pid"; then
            kill -KILL "$pid" 2>/dev/null || true
        fi
    done
}

# Cancel every job of the cluster and wait (up to 30 s) until squeue shows none: that ends
# every job step, whose slurmstepd would outlive slurmd otherwise. Runs squeue and scancel
# through "$@" (a command prefix, possibly empty).
cancel_jobs() {
    "$@" squeue --noheader --format=%i 2>/dev/null | xargs -r "$@" scancel || true
    local deadline=$((SECONDS + 30))
    while [ -n "$("$@" squeue --noheader --format=%i 2>/dev/null || true)" ] \
        && [ "$SECONDS" -lt "$deadline" ]; do
        sleep 0.2
    done
}

#!/usr/bin/env bash
#SBATCH --job-name=archipel
#SBATCH --nodes=2
#SBATCH --ntasks=8
#SBATCH --time=01:00:00
#SBATCH --output=archipel-%j.out
#
# One archipel run over a Slurm allocation: a Zenoh router and the coordinator on the first
# node, one island process per Slurm task over all allocated nodes, every one of them a job
# step (srun). The job ends when the coordinator does; its exit code is the job's.
#
#   sbatch deploy/slurm/archipel.sbatch                      # the #SBATCH defaults above
#   SCENARIO=dtlz2 GENERATIONS=400 sbatch --nodes=4 --ntasks=32 deploy/slurm/archipel.sbatch
#
# Parameters (environment; sbatch passes the submitting shell's environment on):
#   SCENARIO     a scenario TOML file, or a built-in problem (dtlz1..dtlz4)  [scenarios/paper.toml]
#   RUN          the run's name on the bus                                    [archipel-JOBID]
#   ISLANDS      island processes, at most the job's tasks                    [SLURM_NTASKS]
#   GENERATIONS  generations per island                                       [the scenario's]
#   OUT          the result folder, written on the first node                 [results/RUN]
#   PORT         the router's TCP port on the first node                      [7447]
#   ARCHIPEL     the archipel executable, or the venv holding it (the same path on every
#                node)                                                        [archipel on PATH]
#   COORDINATOR_ARGS  further coordinator options, split on spaces, e.g. "--seed 7 --topology full"
#
# Relative paths are relative to the directory sbatch was called from. See README.md here
# for watching and steering the run with `archipel ctl` from the login node.
set -euo pipefail

die() {
    echo "archipel.sbatch: $*" >&2
    exit 2
}

[ -n "${SLURM_JOB_ID:-}" ] || die "not inside a Slurm job (submit with sbatch)"
archipel=${ARCHIPEL:-archipel}
[ -d "$archipel" ] && archipel=$archipel/bin/archipel
command -v "$archipel" >/dev/null || die "no archipel executable at '$archipel' (set ARCHIPEL)"
scenario=${SCENARIO:-scenarios/paper.toml}
run=${RUN:-archipel-$SLURM_JOB_ID}
islands=${ISLANDS:-$SLURM_NTASKS}
out=${OUT:-results/$run}
port=${PORT:-7447}
read -ra extra <<<"${COORDINATOR_ARGS:-}"
[[ $islands =~ ^[1-9][0-9]*$ && $islands -le $SLURM_NTASKS ]] \
    || die "ISLANDS must be 1..$SLURM_NTASKS (the job's tasks), got '$islands'"
if [[ $scenario == *.toml ]]; then
    problem=("$scenario")
else
    problem=(--problem "$scenario")
fi
[ -n "${GENERATIONS:-}" ] && extra+=(--generations "$GENERATIONS")

# The run secret every message is authenticated with: ARCHIPEL_SECRET if set, else a new
# one in $out/run.secret (mode 0600), for `archipel ctl --secret-file` from the login node.
# Job steps inherit the environment.
if [ -z "${ARCHIPEL_SECRET:-}" ]; then
    mkdir -p "$out"
    secret_file=$out/run.secret
    [ -f "$secret_file" ] || (umask 077 && od -An -tx1 -N32 /dev/urandom | tr -d ' \n' >"$secret_file")
    ARCHIPEL_SECRET=$(cat "$secret_file")
fi
export ARCHIPEL_SECRET

mapfile -t nodes < <(scontrol show hostnames "$SLURM_JOB_NODELIST")
first=${nodes[0]}
endpoint=tcp/$first:$port
echo "archipel.sbatch: job $SLURM_JOB_ID, run $run, $islands islands on ${nodes[*]}," \
    "router $endpoint, results in $out"

# SIGTERM to the tasks of this job's step named $1 (signalling srun would SIGKILL them).
term_step() {
    squeue --steps --jobs "$SLURM_JOB_ID" --noheader --format="%i %j" \
        | awk -v name="$1" '$2 == name { print $1 }' | xargs -r scancel --signal=TERM
}

# Background steps (srun processes). On any exit their tasks get SIGTERM, so the router
# and islands close cleanly (and a coordinator still running writes its results); srun is
# killed only after 20 s. Slurm also ends every step when the job ends.
steps=()
# shellcheck disable=SC2317 # run by the EXIT trap
cleanup() {
    local pid deadline=$((SECONDS + 20))
    scancel --signal=TERM "$SLURM_JOB_ID" 2>/dev/null || true
    for pid in "${steps[@]}"; do
        while kill -0 "$pid" 2>/dev/null && [ "$SECONDS" -lt "$deadline" ]; do
            sleep 0.2
        done
        kill "$pid" 2>/dev/null || true
    done
    wait || true
}
trap cleanup EXIT

# The router and the coordinator share the first node's CPUs with the islands (--overlap).
on_first=(srun --nodes=1 --ntasks=1 --nodelist="$first" --overlap)
"${on_first[@]}" --job-name=router "$archipel" router --listen "tcp/0.0.0.0:$port" &
router=$!
steps+=("$router")

# Wait for the router's port (a TCP connect from this node, the first one).
deadline=$((SECONDS + 60))
until (: <"/dev/tcp/$first/$port") 2>/dev/null; do
    kill -0 "$router" 2>/dev/null || die "the router step ended before listening"
    [ "$SECONDS" -lt "$deadline" ] || die "the router is not listening on $endpoint after 60 s"
    sleep 0.2
done

"${on_first[@]}" --job-name=coordinator "$archipel" coordinator "${problem[@]}" \
    --mode client --connect "$endpoint" --run "$run" --islands "$islands" --out "$out" \
    --quiet "${extra[@]}" &
coordinator=$!
steps+=("$coordinator")

# One island per task; they wait up to 120 s for the coordinator to answer, and one that
# fails does not end the others (--kill-on-bad-exit=0).
srun --job-name=islands --ntasks="$islands" --kill-on-bad-exit=0 "$archipel" island \
    --mode client --connect "$endpoint" --run "$run" --timeout 120 &
island_step=$!
steps+=("$island_step")

# Islands that fail before the run ends would leave the coordinator waiting: stop it then.
rc=0
wait -n "$coordinator" "$island_step" || rc=$?
if kill -0 "$coordinator" 2>/dev/null; then
    if [ "$rc" -ne 0 ]; then
        echo "archipel.sbatch: the island step failed (exit $rc); stopping the run" >&2
        term_step coordinator
    fi
    rc=0
    wait "$coordinator" || rc=$?
fi
echo "archipel.sbatch: coordinator exit $rc; results in $out"
exit "$rc"

#!/usr/bin/env bash
# A real Slurm on this machine, end to end: installs slurm-wlm and munge (apt, when missing),
# starts a one-node cluster (a munge key, a slurm.conf for this host with all its CPUs,
# munged, slurmctld and slurmd, all private to a work folder), submits a bundled study as a
# 4-task array plus the dependent merge job (submit.sh), waits for them, runs the same study
# unsharded, compares the merged runs.parquet with it row for row (NaN = NaN), and stops the
# daemons it started, by their PIDs. Run as root (apt, daemons):
#
#   cluster/slurm/local-cluster.sh
#
# Settings (environment): STUDY (default studies/rig_noise.toml), SAMPLES (200), SHARDS (4),
# PROFILE (cargo profile of the binaries, release), WORK (the work folder, a new one in /tmp),
# SLURM_PORTS (two free ports for slurmctld and slurmd, default "6917 6918").
# Exit status: 0 when the merged result equals the unsharded run, 1 when not, 2 on a failure
# to set the cluster up.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
study=$(realpath "${STUDY:-$repo/studies/rig_noise.toml}")
samples=${SAMPLES:-200}
shards=${SHARDS:-4}
profile=${PROFILE:-release}
work=${WORK:-$(mktemp -d /tmp/pouch-slurm.XXXXXX)}
read -r ctld_port slurmd_port <<<"${SLURM_PORTS:-6917 6918}"
say() { echo "local-cluster: $*"; }
die() { echo "local-cluster: $*" >&2; exit 2; }

[[ $(id -u) == 0 ]] || die "run as root (apt and the daemons need it)"
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    say "installing slurm-wlm and munge"
    DEBIAN_FRONTEND=noninteractive apt-get install -y slurm-wlm munge >/dev/null ||
        die "apt-get install slurm-wlm munge failed"
fi
say "$(slurmctld -V), $(munged -V 2>&1 | head -1)"

say "building pouch-mc ($profile)"
(cd "$repo" && cargo build -q --profile "$profile" -p pouch-montecarlo --bin pouch-mc --example same_runs) ||
    die "cargo build failed"
target=$repo/target/$([[ $profile == dev ]] && echo debug || echo "$profile")
export POUCH_MC=$target/pouch-mc

# Everything the cluster writes lives in $work; nothing in /etc is touched.
mkdir -p "$work"/{munge,spool,state,log}
chmod 700 "$work/munge"
pids=()
stop() {
    local pid
    for pid in "${pids[@]}"; do
        kill "$pid" 2>/dev/null || true
    done
    for pid in "${pids[@]}"; do
        while kill -0 "$pid" 2>/dev/null; do sleep 0.2; done
    done
    ((${#pids[@]})) && say "stopped the daemons it started (PIDs ${pids[*]})"
}
trap stop EXIT
pid_of() { # waits for a daemon's PID file
    local i
    for i in $(seq 100); do
        [[ -s $1 ]] && { cat "$1"; return; }
        sleep 0.1
    done
    die "no PID file $1 (see $work/log)"
}

mungekey --create --keyfile="$work/munge/munge.key" --force
munged --force --socket="$work/munge/socket" --key-file="$work/munge/munge.key" \
    --pid-file="$work/munge/munged.pid" --log-file="$work/log/munged.log" \
    --seed-file="$work/munge/seed" || die "munged did not start (see $work/log/munged.log)"
pids+=("$(pid_of "$work/munge/munged.pid")")

host=$(hostname -s)
export SLURM_CONF=$work/slurm.conf
cat >"$SLURM_CONF" <<CONF
ClusterName=pouch-local
SlurmctldHost=$host
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$work/munge/socket
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
MinJobAge=3600
NodeName=$host CPUs=$(nproc) State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld -f "$SLURM_CONF" || die "slurmctld did not start (see $work/log/slurmctld.log)"
pids+=("$(pid_of "$work/slurmctld.pid")")
slurmd -f "$SLURM_CONF" || die "slurmd did not start (see $work/log/slurmd.log)"
pids+=("$(pid_of "$work/slurmd.pid")")
say "munged, slurmctld, slurmd started (PIDs ${pids[*]}), config $SLURM_CONF"
for i in $(seq 150); do
    state=$(sinfo -h -N -o %T 2>/dev/null | head -1 || true)
    [[ $state == idle ]] && break
    sleep 0.2
done
[[ $state == idle ]] || die "node not idle (state '$state'; see $work/log)"
say "node $host idle with $(nproc) CPUs"

read -r array merge < <("$here/submit.sh" "$study" "$samples" "$shards" "$work/out")
say "submitted array job $array (tasks 0-$((shards - 1))) and merge job $merge (afterok:$array)"
for i in $(seq 3600); do
    [[ -z $(squeue -h -j "$array,$merge" 2>/dev/null) ]] && break
    sleep 1
done
jobs=$(scontrol -o show job "$array"; scontrol -o show job "$merge")
say "jobs:"
while read -r line; do
    field() { grep -o "$1=[^ ]*" <<<"$line" | head -1 || true; }
    echo "  $(field JobId) $(field ArrayJobId) $(field ArrayTaskId) $(field JobName) $(field JobState) $(field ExitCode)"
done <<<"$jobs"
failed=$(grep -v 'JobState=COMPLETED' <<<"$jobs" || true)
[[ -z $failed ]] || { echo "$failed" >&2; die "a job did not complete (logs: $work/out/slurm-*.out)"; }

say "unsharded run of the same study, seed and samples"
"$POUCH_MC" run "$study" --samples "$samples" --out "$work/whole" --quiet ${SEED:+--seed "$SEED"}
say "comparing $work/out/all/runs.parquet with $work/whole/runs.parquet"
if "$target/examples/same_runs" "$work/out/all/runs.parquet" "$work/whole/runs.parquet"; then
    say "OK: the merged Slurm run equals the unsharded run"
else
    say "MISMATCH"
    exit 1
fi

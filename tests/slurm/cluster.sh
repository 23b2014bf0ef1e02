#!/usr/bin/env bash
# A one-node Slurm cluster on localhost for tests (sourced by tests/slurm/run.sh).
#   slurm_cluster_start DIR   writes DIR/etc/slurm.conf, starts munged, slurmctld, slurmd (as the
#                             current user; root in CI containers), waits until the node is idle.
#                             Returns 0 when ready, 77 when Slurm cannot start here at all.
#   slurm_cluster_stop DIR    stops the daemons started by slurm_cluster_start (by their pid files).
# Exports SLURM_CONF, so sbatch/squeue/scancel of this shell talk to this cluster.

slurm_cluster_install() {
  local need=()
  for b in sbatch slurmctld slurmd munged; do command -v "$b" >/dev/null 2>&1 || need=(slurm-wlm munge); done
  [ "${#need[@]}" -eq 0 ] && return 0
  if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "slurm: sbatch/slurmctld/munged missing and cannot apt-get install them (not root or no apt)" >&2
    return 77
  fi
  echo "slurm: installing slurm-wlm munge (apt-get)" >&2
  export DEBIAN_FRONTEND=noninteractive
  timeout 600 apt-get -o DPkg::Lock::Timeout=300 install -y --no-install-recommends slurm-wlm munge >&2 ||
    { timeout 300 apt-get update >&2 && timeout 600 apt-get -o DPkg::Lock::Timeout=300 install -y --no-install-recommends slurm-wlm munge >&2; } ||
    { echo "slurm: apt-get install slurm-wlm munge failed" >&2; return 77; }
}

slurm_cluster_start() {
  local d="$1"
  mkdir -p "$d/etc" "$d/state" "$d/spool" "$d/log" "$d/run" "$d/munge"
  chmod 700 "$d/munge"
  local user cpus mem host
  user="$(id -un)"
  # The machine's cores: nproc alone honours OMP_NUM_THREADS, and with OMP_NUM_THREADS=1 the node
  # had one CPU and the 2-rank job of run.sh waited (PartitionConfig) until the test timed out.
  cpus="$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)"
  mem="$(awk '/MemTotal/ {printf "%d", $2/1024*0.8}' /proc/meminfo)"
  host="localhost"
  # munge: its own key, socket and pid in DIR (no system daemon is touched).
  dd if=/dev/urandom of="$d/munge/munge.key" bs=1024 count=1 status=none
  chmod 400 "$d/munge/munge.key"
  munged --key-file="$d/munge/munge.key" --socket="$d/munge/munge.socket" --pid-file="$d/munge/munged.pid" \
    --log-file="$d/log/munged.log" --seed-file="$d/munge/seed" --force >"$d/log/munged.out" 2>&1 || {
      echo "slurm: munged does not start: $(tail -3 "$d/log/munged.out" "$d/log/munged.log" 2>/dev/null)" >&2; return 77; }
  cat >"$d/etc/slurm.conf" <<CONF
ClusterName=ccmpdtest
SlurmctldHost=$host
SlurmUser=$user
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$d/munge/munge.socket
CredType=cred/munge
SlurmctldPort=$((17000 + RANDOM % 2000))
SlurmdPort=$((19000 + RANDOM % 2000))
StateSaveLocation=$d/state
SlurmdSpoolDir=$d/spool
SlurmctldPidFile=$d/run/slurmctld.pid
SlurmdPidFile=$d/run/slurmd.pid
SlurmctldLogFile=$d/log/slurmctld.log
SlurmdLogFile=$d/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MinJobAge=600
MaxArraySize=10001
NodeName=$host NodeHostname=$(hostname) CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
  # Slurm's compiled-in PluginDir is right for a distribution package; SLURM_PLUGIN_DIR overrides it.
  [ -n "${SLURM_PLUGIN_DIR:-}" ] && echo "PluginDir=$SLURM_PLUGIN_DIR" >>"$d/etc/slurm.conf"
  export SLURM_CONF="$d/etc/slurm.conf"
  slurmctld -c -f "$SLURM_CONF" >"$d/log/slurmctld.out" 2>&1 || {
    echo "slurm: slurmctld does not start: $(tail -5 "$d/log/slurmctld.out" "$d/log/slurmctld.log" 2>/dev/null)" >&2; return 77; }
  slurmd -f "$SLURM_CONF" -N "$host" >"$d/log/slurmd.out" 2>&1 || {
    echo "slurm: slurmd does not start: $(tail -5 "$d/log/slurmd.out" "$d/log/slurmd.log" 2>/dev/null)" >&2; return 77; }
  local i state=""
  for i in $(seq 1 60); do
    state="$(sinfo -h -n "$host" -o '%T' 2>/dev/null | head -1)"
    case "$state" in idle*|mixed*|allocated*) break ;; esac
    [ $((i % 10)) -eq 0 ] && scontrol update NodeName="$host" State=RESUME >/dev/null 2>&1
    sleep 0.5
  done
  case "$state" in idle*|mixed*|allocated*) ;; *)
    echo "slurm: the node does not come up (state '$state'): $(tail -5 "$d/log/slurmctld.log" "$d/log/slurmd.log" 2>/dev/null)" >&2
    return 77 ;;
  esac
  echo "slurm: cluster up (node $host, $cpus CPUs, ${mem} MB, conf $SLURM_CONF)" >&2
}

slurm_cluster_stop() {
  local d="$1" f pid
  for f in "$d/run/slurmd.pid" "$d/run/slurmctld.pid" "$d/munge/munged.pid"; do
    [ -s "$f" ] || continue
    pid="$(cat "$f")"
    kill "$pid" 2>/dev/null || true
  done
  for i in $(seq 1 20); do
    local alive=0
    for f in "$d/run/slurmd.pid" "$d/run/slurmctld.pid" "$d/munge/munged.pid"; do
      [ -s "$f" ] && kill -0 "$(cat "$f")" 2>/dev/null && alive=1
    done
    [ "$alive" -eq 0 ] && return 0
    sleep 0.25
  done
  for f in "$d/run/slurmd.pid" "$d/run/slurmctld.pid" "$d/munge/munged.pid"; do
    [ -s "$f" ] && kill -9 "$(cat "$f")" 2>/dev/null || true
  done
}

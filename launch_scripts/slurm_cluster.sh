#!/usr/bin/env bash
# A one-host Slurm cluster of its own in a folder: its own munge key and socket, its own
# slurm.conf (one node, this host; one partition, "qvec"), its own ports, state and logs, so that
# it neither needs nor touches a system Slurm. The Slurm tests start one per test and stop it.
#
#   launch_scripts/slurm_cluster.sh start DIR   # writes DIR/slurm.conf, starts munged, slurmctld, slurmd
#   launch_scripts/slurm_cluster.sh stop DIR    # cancels every job, stops the daemons, waits for them
#   launch_scripts/slurm_cluster.sh env DIR     # prints the SLURM_CONF line a shell needs to use it
#
# Clients (sbatch, squeue, scontrol, qvec reproduce --launcher slurm) reach this cluster through
# SLURM_CONF=DIR/slurm.conf; the munge socket is named in its AuthInfo, so nothing else is
# needed. Ports: SlurmctldPort and SlurmdPort from QVEC_SLURM_PORT (default: 6100-7299, from a
# checksum of DIR's name), so that two clusters on one host do not meet and no DDS port is taken. Needs root (munged and slurmd run as
# root here) and Debian's slurmctld slurmd slurm-client munge (launch_scripts/setup.sh installs them).
set -euo pipefail
cmd="${1:-}"
dir="${2:-}"
[[ "$cmd" =~ ^(start|stop|env)$ && -n "$dir" ]] || { echo "usage: $0 start|stop|env DIR" >&2; exit 2; }
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
conf="$dir/slurm.conf"

wait_gone() { # pidfile name: wait up to 30 s for the process to end, then kill it
  local pidfile="$1" name="$2" pid
  [[ -f "$pidfile" ]] || return 0
  pid="$(cat "$pidfile" 2>/dev/null || true)"
  [[ -n "$pid" ]] || return 0
  for _ in $(seq 300); do kill -0 "$pid" 2>/dev/null || { rm -f "$pidfile"; return 0; }; sleep 0.1; done
  echo "slurm_cluster.sh: $name (pid $pid) did not stop in 30 s; killing it" >&2
  kill -9 "$pid" 2>/dev/null || true
  rm -f "$pidfile"
}

case "$cmd" in
env)
  echo "export SLURM_CONF=$conf"
  ;;
stop)
  if [[ -f "$conf" ]]; then
    SLURM_CONF="$conf" scancel --full --quiet --user=root 2>/dev/null || true
    # Jobs first (their tasks end their runs' nodes on SIGTERM), then the daemons.
    for _ in $(seq 300); do
      [[ -z "$(SLURM_CONF="$conf" squeue -h -o %i 2>/dev/null)" ]] && break
      sleep 0.1
    done
  fi
  for d in slurmd slurmctld munged; do
    [[ -f "$dir/$d.pid" ]] && kill "$(cat "$dir/$d.pid")" 2>/dev/null || true
  done
  wait_gone "$dir/slurmd.pid" slurmd
  wait_gone "$dir/slurmctld.pid" slurmctld
  wait_gone "$dir/munged.pid" munged
  ;;
start)
  [[ $(id -u) -eq 0 ]] || { echo "slurm_cluster.sh: needs root (munged and slurmd run as root)" >&2; exit 1; }
  for b in munged slurmctld slurmd sbatch squeue scontrol; do
    command -v "$b" >/dev/null || [[ -x "/usr/sbin/$b" ]] || { echo "slurm_cluster.sh: $b is missing (launch_scripts/setup.sh installs slurmctld slurmd slurm-client munge)" >&2; exit 1; }
  done
  PATH="$PATH:/usr/sbin"
  # Below RTPS's ports (7400 + 250 * domain + ...) and the ephemeral range, above X11's.
  port="${QVEC_SLURM_PORT:-$((6100 + $(cksum <<<"$dir" | cut -d' ' -f1) % 600 * 2))}"
  host="$(hostname -s)"
  cpus="$(nproc)"
  mem_mb="$(awk '/MemTotal/ { print int($2 / 1024) - 1024 }' /proc/meminfo)"
  mkdir -p "$dir/state" "$dir/spool" "$dir/log" "$dir/munge"
  chmod 700 "$dir/munge"
  [[ -f "$dir/munge/munge.key" ]] || { head -c 1024 /dev/urandom >"$dir/munge/munge.key"; chmod 400 "$dir/munge/munge.key"; }
  cat >"$conf" <<EOF
# A one-host test cluster written by launch_scripts/slurm_cluster.sh; stop it with its "stop".
ClusterName=qvec$port
SlurmctldHost=$host
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
# No cgroups: the process tracker follows the job's process tree (containers often lack a
# writable cgroup hierarchy).
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
# Ended jobs stay visible to scontrol for an hour (there is no accounting database for sacct).
MinJobAge=3600
KillWait=30
ReturnToService=2
MpiDefault=none
SchedulerType=sched/backfill
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=qvec Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  munged --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket" \
    --pid-file="$dir/munged.pid" --log-file="$dir/log/munged.log" --seed-file="$dir/munge/munge.seed" --force
  export SLURM_CONF="$conf"
  slurmctld -f "$conf"
  slurmd -f "$conf"
  # Ready when the node takes jobs.
  for _ in $(seq 600); do
    state="$(sinfo -h -n "$host" -o %t 2>/dev/null || true)"
    [[ "$state" =~ ^(idle|mix|alloc)$ ]] && { echo "slurm_cluster.sh: cluster up ($conf, node $host, $cpus CPUs, partition qvec)"; exit 0; }
    sleep 0.1
  done
  echo "slurm_cluster.sh: the node did not come up in 60 s (state '${state:-none}'); logs in $dir/log" >&2
  tail -n 20 "$dir/log/"*.log >&2 || true
  "$0" stop "$dir"
  exit 1
  ;;
esac

#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for the end-to-end Slurm test: installs
# Debian's slurm-wlm and munge when missing, writes a minimal slurm.conf (this host, all
# its CPUs, one partition `debug`), and starts munged, slurmctld and slurmd. Needs root.
# Idempotent: a cluster that already answers `sinfo` is left alone.
# Usage: deploy/slurm/local-cluster.sh [start|stop]
set -euo pipefail
action="${1:-start}"
conf=/etc/slurm/slurm.conf

stop() {
  pkill -x slurmd 2>/dev/null || true
  pkill -x slurmctld 2>/dev/null || true
}

if [ "$action" = stop ]; then
  stop
  exit 0
fi

if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q >/dev/null || echo "apt-get update reported errors; installing from the indexes it has"
  apt-get install -y -q slurm-wlm munge >/dev/null
fi

if sinfo -h >/dev/null 2>&1 && [ "$(sinfo -h -o %t | head -1)" = idle ]; then
  echo "slurm: already up"
  exit 0
fi

host="$(hostname -s)"
cpus="$(nproc)"
mem_mb="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge
cat >"$conf" <<CONF
ClusterName=raftsweep-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
JobRequeue=1
KillWait=30
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF

# munge: a key readable by its daemon only, then the daemon (as root: no systemd here).
if ! [ -s /etc/munge/munge.key ]; then
  dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null
fi
chown munge:munge /etc/munge/munge.key /run/munge /var/lib/munge /var/log/munge 2>/dev/null || true
chmod 400 /etc/munge/munge.key
if ! pgrep -x munged >/dev/null; then
  su -s /bin/sh munge -c /usr/sbin/munged 2>/dev/null || /usr/sbin/munged --force
fi

stop
slurmctld -i
slurmd
for _ in $(seq 1 60); do
  state="$(sinfo -h -o %t 2>/dev/null | head -1 || true)"
  [ "$state" = idle ] && break
  sleep 1
done
sinfo
[ "$(sinfo -h -o %t | head -1)" = idle ] || {
  echo "slurm did not come up; logs:"
  tail -20 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log
  exit 1
}

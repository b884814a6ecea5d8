#!/bin/bash
# Starts a one-node Slurm on this machine for the real-Slurm sweep test: munged, slurmctld
# and slurmd for localhost, one partition, proctrack/linuxproc (no cgroups in containers).
# Needs Debian's slurm-wlm and munge and root (or sudo). Idempotent: a running cluster is kept.
set -euo pipefail
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
if [ -n "$(command -v scontrol)" ] && scontrol ping 2>/dev/null | grep -q UP && sinfo -h -o %T 2>/dev/null | grep -qE "idle|mix|alloc"; then
  echo "slurm-up: a cluster is already up"; exit 0
fi
$sudo mkdir -p /run/munge /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /etc/slurm
$sudo chown munge:munge /run/munge
[ -s /etc/munge/munge.key ] || $sudo /usr/sbin/mungekey --create --force
as_munge="runuser -u munge --"
if [ -n "$sudo" ]; then as_munge="sudo -u munge"; fi
pgrep -x munged >/dev/null || $as_munge /usr/sbin/munged
$sudo tee /etc/slurm/slurm.conf >/dev/null <<CONF
ClusterName=paint-ci
SlurmctldHost=${host}
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
SlurmUser=root
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
NodeName=${host} CPUs=${cpus} RealMemory=${mem_mb} State=UNKNOWN
PartitionName=ci Nodes=${host} Default=YES MaxTime=INFINITE State=UP
CONF
pgrep -x slurmctld >/dev/null || $sudo /usr/sbin/slurmctld
pgrep -x slurmd >/dev/null || $sudo /usr/sbin/slurmd
for _ in $(seq 1 30); do
  if sinfo -h -o %T 2>/dev/null | grep -qE "idle|mix|alloc"; then
    echo "slurm-up: one node (${host}, ${cpus} CPUs) up"; exit 0
  fi
  sleep 1
done
echo "slurm-up: the node did not come up; the logs:" >&2
tail -20 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log >&2 || true
exit 1

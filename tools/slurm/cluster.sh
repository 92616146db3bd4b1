#!/usr/bin/env bash
#! A one-node Slurm cluster on this machine, for the cluster test (tools/slurm/ci.sh).
#!
#! usage: tools/slurm/cluster.sh start STATE_DIR   # installs slurm-wlm and munge when missing,
#!                                                  # writes STATE_DIR/slurm.conf, starts munged,
#!                                                  # slurmctld and slurmd, waits for the node idle
#!        tools/slurm/cluster.sh stop STATE_DIR    # stops what start started (by pid)
#! Needs root. Exit 2 from start: the packages could not be installed (the caller skips).
#! Clients find the cluster through SLURM_CONF=STATE_DIR/slurm.conf.
set -euo pipefail

cmd=${1:?usage: cluster.sh start|stop STATE_DIR}
state=${2:?usage: cluster.sh start|stop STATE_DIR}
mkdir -p "$state"
state=$(cd "$state" && pwd)
conf=$state/slurm.conf

install_packages() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null \
        && command -v munged >/dev/null && command -v sbatch >/dev/null; then
        return 0
    fi
    [ "$(id -u)" = 0 ] || { echo "cluster.sh: not root, cannot install slurm-wlm and munge" >&2; return 1; }
    echo "cluster.sh: installing slurm-wlm and munge" >&2
    export DEBIAN_FRONTEND=noninteractive
    if ! apt-get install -y -q slurm-wlm munge >"$state/apt.log" 2>&1; then
        apt-get update -q >>"$state/apt.log" 2>&1 || return 1
        apt-get install -y -q slurm-wlm munge >>"$state/apt.log" 2>&1 || return 1
    fi
}

start_munge() {
    # A munged already answering (a system one) is used as it is.
    if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
        return 0
    fi
    mkdir -p /etc/munge /run/munge /var/lib/munge /var/log/munge
    if [ ! -s /etc/munge/munge.key ]; then
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    fi
    chown munge:munge /etc/munge/munge.key /run/munge /var/lib/munge /var/log/munge
    chmod 0400 /etc/munge/munge.key
    chmod 0755 /run/munge
    runuser -u munge -- /usr/sbin/munged --pid-file=/run/munge/munged.pid
    for _ in $(seq 50); do
        if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
            # Ours to stop at the end (a munged found running is left alone).
            cp /run/munge/munged.pid "$state/munged.pid"
            return 0
        fi
        sleep 0.2
    done
    echo "cluster.sh: munged does not answer" >&2
    return 1
}

write_conf() {
    local host cpus mem
    host=$(hostname -s)
    cpus=$(nproc)
    # Leave a quarter of the memory to the rest of the machine.
    mem=$(awk '/MemTotal/ { printf "%d", $2 / 1024 * 3 / 4 }' /proc/meminfo)
    mkdir -p "$state/spool/ctld" "$state/spool/d" "$state/log"
    cat >"$conf" <<CONF
ClusterName=octosurf
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$state/log/jobcomp.txt
MpiDefault=none
ReturnToService=2
SlurmctldPort=6917
SlurmdPort=6918
StateSaveLocation=$state/spool/ctld
SlurmdSpoolDir=$state/spool/d
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd.pid
SlurmctldLogFile=$state/log/slurmctld.log
SlurmdLogFile=$state/log/slurmd.log
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=600
KillWait=5
Waittime=0
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=2
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=octosurf Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
    echo "SLURM_CONF=$conf" >"$state/env"
}

wait_idle() {
    local host
    host=$(hostname -s)
    for _ in $(seq 120); do
        local st
        st=$(SLURM_CONF=$conf sinfo -h -n "$host" -o %T 2>/dev/null || true)
        case $st in
            idle*|mixed*|allocated*) return 0 ;;
        esac
        sleep 0.5
    done
    echo "cluster.sh: node $host not idle after 60 s (sinfo: ${st:-no answer}); logs in $state/log" >&2
    return 1
}

stop_pid() {
    local file=$1 pid
    [ -s "$file" ] || return 0
    pid=$(cat "$file")
    if kill -0 "$pid" 2>/dev/null; then
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -0 "$pid" 2>/dev/null && kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$file"
}

case $cmd in
start)
    install_packages || exit 2
    start_munge
    write_conf
    SLURM_CONF=$conf /usr/sbin/slurmctld -i -f "$conf"
    SLURM_CONF=$conf /usr/sbin/slurmd -f "$conf"
    wait_idle
    ;;
stop)
    stop_pid "$state/slurmd.pid"
    stop_pid "$state/slurmctld.pid"
    stop_pid "$state/munged.pid"
    ;;
*)
    echo "usage: cluster.sh start|stop STATE_DIR" >&2
    exit 64
    ;;
esac

#!/usr/bin/env bash
# A real one-node SLURM cluster on this Debian 12 host, for `make slurm-check` and tests/test_slurm.py:
#
#   experiments/slurm/cluster.sh up       # install what is missing, configure, start, wait for an idle node
#   experiments/slurm/cluster.sh down     # cancel its jobs, stop the daemons `up` started (pid files)
#   experiments/slurm/cluster.sh status   # sinfo + squeue, exit 1 when it is not up
#   experiments/slurm/cluster.sh env      # `export SLURM_CONF=...`: eval it to use the cluster's sbatch/srun
#
# Debian's SLURM 22.05 (slurmctld, slurmd, slurm-client) and munge, plus slurmdbd on a private MariaDB:
# submitit (hydra/launcher=slurm*) reads job states with `sacct`, which answers only from an accounting
# database; without one its SlurmInfoWatcher keeps a job that left no result (a cancelled one) UNKNOWN,
# which it counts as not done, and the launcher would wait for it forever.
# Everything lives under $SLURM_DIR (default <repo>/outputs/slurm, git-ignored): slurm.conf and
# slurmdbd.conf, the munge key and socket, the MariaDB data, spool and state folders, pid files and logs
# (log/). The node is this host, as `slurmd -C` describes it (CPUs, sockets, cores, memory), at
# 127.0.0.1; no cgroup plugins (proctrack/linuxproc, task/none). Daemons run as root (this is a
# throwaway test cluster: SlurmUser=root) and inherit the caller's nice value, as do their jobs.
# Ports: $SLURM_PORT_BASE (default 16817) for slurmctld, +1 slurmd, +2 slurmdbd, +3 MariaDB (127.0.0.1).
set -euo pipefail

REPO="$(cd "$(dirname "$0")/../.." && pwd)"
D="${SLURM_DIR:-$REPO/outputs/slurm}"
mkdir -p "$D"
D="$(cd "$D" && pwd)"
BASE="${SLURM_PORT_BASE:-16817}"
CTLD_PORT=$BASE
SLURMD_PORT=$((BASE + 1))
DBD_PORT=$((BASE + 2))
DB_PORT=$((BASE + 3))
CLUSTER=vil
PARTITION=cpu
PACKAGES=(munge slurmctld slurmd slurm-client slurmdbd mariadb-server-core mariadb-client-core)
export SLURM_CONF="$D/etc/slurm.conf"
SOCK="$D/munge/munge.socket"
DBSOCK="$D/db/mysqld.sock"
DBPASS_FILE="$D/db/slurm.pass"
# the daemons `up` starts, in start order; `down` stops them in the reverse one
DAEMONS=(munged mariadbd slurmdbd slurmctld slurmd)

log() { echo "slurm-cluster: $*"; }
die() { echo "slurm-cluster: $*" >&2; exit 1; }

install_missing() {
  local missing=() p
  for p in "${PACKAGES[@]}"; do
    [ "$(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null)" = installed ] || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  log "installing ${missing[*]}"
  # the packages' postinst scripts start munge/slurm system-wide unless policy-rc.d says no: this
  # cluster runs its own daemons from $D, so none may start (an existing policy-rc.d is left as it is)
  local policy=/usr/sbin/policy-rc.d made=0
  if [ ! -e "$policy" ]; then
    printf '#!/bin/sh\nexit 101\n' | tee "$policy" >/dev/null
    chmod 755 "$policy"
    made=1
  fi
  local rc=0
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      "${missing[@]}" >/dev/null; } || rc=$?
  [ $made -eq 0 ] || rm -f "$policy"
  [ $rc -eq 0 ] || die "apt-get failed (exit $rc) installing ${missing[*]}"
}

# pid of a daemon `up` started, if it is still that daemon (a pid file left by a dead one, its pid
# reused by another process, does not count)
pid_of() {
  local f="$D/run/$1.pid" pid
  [ -s "$f" ] || return 1
  pid="$(tr -d ' \n' <"$f")"
  [ -n "$pid" ] && [ -r "/proc/$pid/comm" ] || return 1
  [ "$(cat "/proc/$pid/comm")" = "$1" ] || return 1
  echo "$pid"
}

wait_for() {  # wait_for SECONDS WHAT COMMAND...: poll until COMMAND succeeds
  local t=$1 what=$2
  shift 2
  local end=$((SECONDS + t))
  until "$@" >/dev/null 2>&1; do
    [ $SECONDS -lt $end ] || { log "no $what after ${t}s"; return 1; }
    sleep 0.5
  done
}

write_configs() {
  mkdir -p "$D"/{etc,munge,db,run,log,spool/ctld,spool/d}
  chmod 755 "$D/munge"  # munged: its socket's folder must be searchable by all
  chmod 700 "$D/db"
  if [ ! -s "$D/munge/munge.key" ]; then
    mungekey --create --keyfile="$D/munge/munge.key" --force
    chmod 400 "$D/munge/munge.key"
  fi
  [ -s "$DBPASS_FILE" ] || (umask 077 && head -c 18 /dev/urandom | base64 | tr -d '/+=' >"$DBPASS_FILE")
  # the node as slurmd sees this host: "NodeName=<host> CPUs=.. Boards=.. ... RealMemory=.."
  local node
  node="$(slurmd -C | head -n1)"
  [[ "$node" == NodeName=* ]] || die "slurmd -C printed no node line: $node"
  NODE="${node%% *}"
  NODE="${NODE#NodeName=}"
  local cpus mem
  cpus="$(grep -o 'CPUs=[0-9]*' <<<"$node" | cut -d= -f2)"
  mem="$(grep -o 'RealMemory=[0-9]*' <<<"$node" | cut -d= -f2)"
  cat >"$SLURM_CONF" <<EOF
# written by experiments/slurm/cluster.sh: a one-node cluster on $(hostname), state under $D
ClusterName=$CLUSTER
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$SOCK
StateSaveLocation=$D/spool/ctld
SlurmdSpoolDir=$D/spool/d
SlurmctldPidFile=$D/run/slurmctld.pid
SlurmdPidFile=$D/run/slurmd.pid
SlurmctldLogFile=$D/log/slurmctld.log
SlurmdLogFile=$D/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# no cgroup plugins: processes tracked through /proc, no CPU binding
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=10
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
AccountingStoragePort=$DBD_PORT
# to slurmdbd, the munge socket (clients ignore AuthInfo there)
AccountingStoragePass=$SOCK
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
# a job that asks for no memory gets its CPUs' share, not the whole node (submitit's jobs ask: mem_gb)
DefMemPerCPU=$((mem / cpus))
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
# a cancelled job's processes get SIGTERM, then SIGKILL this many seconds later
KillWait=5
MinJobAge=300
InactiveLimit=0
SlurmdTimeout=120
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=$PARTITION Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
  (umask 077 && cat >"$D/etc/slurmdbd.conf" <<EOF
# written by experiments/slurm/cluster.sh
AuthType=auth/munge
AuthInfo=socket=$SOCK
DbdHost=localhost
DbdPort=$DBD_PORT
SlurmUser=root
PidFile=$D/run/slurmdbd.pid
LogFile=$D/log/slurmdbd.log
DebugLevel=info
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort=$DB_PORT
StorageUser=slurm
StoragePass=$(cat "$DBPASS_FILE")
StorageLoc=slurm_acct_db
EOF
  )
}

db() { mariadb --no-defaults --socket="$DBSOCK" -u root "$@"; }

start_munged() {
  pid_of munged >/dev/null && return 0
  rm -f "$SOCK" "$SOCK.lock"
  munged --key-file="$D/munge/munge.key" --socket="$SOCK" --pid-file="$D/run/munged.pid" \
    --log-file="$D/log/munged.log" --seed-file="$D/munge/munged.seed"
  wait_for 20 "munged socket" unmunge_ok
}
unmunge_ok() { munge --socket="$SOCK" -n | unmunge --socket="$SOCK"; }

start_mariadb() {
  if ! pid_of mariadbd >/dev/null; then
    if [ ! -d "$D/db/data/mysql" ]; then
      mariadb-install-db --no-defaults --datadir="$D/db/data" --user=root --skip-test-db \
        --auth-root-authentication-method=socket >"$D/log/mariadb-install.log" 2>&1 \
        || die "mariadb-install-db failed: $D/log/mariadb-install.log"
    fi
    # mariadbd stays in the foreground: started detached, its pid file written by itself
    setsid mariadbd --no-defaults --user=root --datadir="$D/db/data" --socket="$DBSOCK" \
      --port="$DB_PORT" --bind-address=127.0.0.1 --skip-name-resolve --pid-file="$D/run/mariadbd.pid" \
      --log-error="$D/log/mariadb.log" --innodb-buffer-pool-size=128M --innodb-log-file-size=64M --innodb-lock-wait-timeout=900 \
      --performance-schema=OFF </dev/null >/dev/null 2>&1 &
    wait_for 60 "MariaDB" db -e "SELECT 1" || die "MariaDB did not start: $D/log/mariadb.log"
  fi
  db -e "CREATE USER IF NOT EXISTS 'slurm'@'127.0.0.1' IDENTIFIED BY '$(cat "$DBPASS_FILE")';
         ALTER USER 'slurm'@'127.0.0.1' IDENTIFIED BY '$(cat "$DBPASS_FILE")';
         CREATE DATABASE IF NOT EXISTS slurm_acct_db;
         GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';"
}

start_slurm() {
  if ! pid_of slurmdbd >/dev/null; then
    slurmdbd
    wait_for 60 "slurmdbd" sacctmgr -n list cluster || die "slurmdbd did not answer: $D/log/slurmdbd.log"
  fi
  sacctmgr -n -P list cluster format=cluster | grep -qx "$CLUSTER" || sacctmgr -i -Q add cluster "$CLUSTER" >/dev/null
  pid_of slurmctld >/dev/null || slurmctld
  wait_for 60 "slurmctld" scontrol ping || die "slurmctld did not answer: $D/log/slurmctld.log"
  pid_of slurmd >/dev/null || slurmd
  # the node idle (not down, drained or still registering); a node left down by an earlier run resumes
  local end=$((SECONDS + 90)) state=""
  while :; do
    state="$(sinfo -h -n "$NODE" -o '%T' 2>/dev/null | head -n1)"
    [ "$state" = idle ] && break
    if [[ "$state" == down* || "$state" == drain* ]]; then
      scontrol update nodename="$NODE" state=resume >/dev/null 2>&1 || true
    fi
    [ $SECONDS -lt $end ] || die "node $NODE is '${state:-absent}', not idle: $D/log/slurmd.log, slurmctld.log"
    sleep 1
  done
}

as_root() {  # the daemons run as root (slurmd starts job steps as their submitter): re-run through sudo
  [ "$(id -u)" -eq 0 ] && return 0
  command -v sudo >/dev/null || die "run as root (or with sudo): the cluster's daemons run as root"
  exec sudo -n SLURM_DIR="$D" SLURM_PORT_BASE="$BASE" "$0" "$@"
}

cmd_up() {
  install_missing
  write_configs
  start_munged
  start_mariadb
  start_slurm
  log "up: $NODE idle (SLURM_CONF=$SLURM_CONF, logs in $D/log)"
  sinfo
}

stop_daemon() {  # stop_daemon NAME: SIGTERM, then SIGKILL after 30 s
  local pid
  pid="$(pid_of "$1")" || { rm -f "$D/run/$1.pid"; return 0; }
  kill -TERM "$pid" 2>/dev/null || true
  local end=$((SECONDS + 30))
  while [ -d "/proc/$pid" ] && [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$1" ]; do
    if [ $SECONDS -ge $end ]; then
      log "$1 ($pid) ignored SIGTERM for 30 s: SIGKILL"
      kill -KILL "$pid" 2>/dev/null || true
      sleep 1
      break
    fi
    sleep 0.2
  done
  rm -f "$D/run/$1.pid"
}

cmd_down() {
  [ -f "$SLURM_CONF" ] || { log "nothing to stop (no $SLURM_CONF)"; return 0; }
  # the jobs first: slurmstepd outlives slurmd, so a job left running would go on after `down`
  if pid_of slurmctld >/dev/null; then
    scancel --full --quiet --partition="$PARTITION" 2>/dev/null || true  # every user's (we are root)
    local end=$((SECONDS + 60))
    while [ -n "$(squeue -h -o %i 2>/dev/null)" ] && [ $SECONDS -lt $end ]; do sleep 1; done
    [ -z "$(squeue -h -o %i 2>/dev/null)" ] || log "jobs still listed after 60 s: $(squeue -h -o '%i %T' | tr '\n' ' ')"
  fi
  local i
  for ((i = ${#DAEMONS[@]} - 1; i >= 0; i--)); do stop_daemon "${DAEMONS[$i]}"; done
  # the job steps' own processes: a slurmstepd of this cluster still alive would be a job not yet ended
  local left
  left="$(pgrep -a -x slurmstepd 2>/dev/null || true)"
  [ -z "$left" ] || log "job steps still running: $left"
  log "down (state kept in $D; rm -rf it to start afresh)"
}

cmd_status() {
  [ -f "$SLURM_CONF" ] && pid_of slurmctld >/dev/null || { log "not up"; return 1; }
  sinfo
  squeue
}

case "${1:-}" in
  up) as_root up && cmd_up ;;
  down) as_root down && cmd_down ;;
  status) cmd_status ;;
  env) echo "export SLURM_CONF=$SLURM_CONF" ;;
  *) echo "usage: $0 up|down|status|env" >&2; exit 2 ;;
esac

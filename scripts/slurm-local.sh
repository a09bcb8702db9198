#!/usr/bin/env bash
# A one-node Slurm on this host, for the Slurm tests and for users without a
# cluster (README "Sweeps on Slurm").
#
#   scripts/slurm-local.sh up      install slurm-wlm + munge when missing, write
#                                  the config, start munged/slurmctld/slurmd,
#                                  wait until the node is idle
#   scripts/slurm-local.sh down    stop what `up` started (and nothing else)
#   scripts/slurm-local.sh status  what runs, the node's state
#
# No systemd: the daemons run as root in the background, their pid files,
# logs, state and spool under $TWIN_SLURM_DIR (default /var/tmp/twin-slurm).
# The config goes to /etc/slurm/slurm.conf (where sbatch and sinfo look); an
# existing one that this script did not write is never overwritten.
# Idempotent: `up` twice starts nothing the second time.
set -euo pipefail

DIR="${TWIN_SLURM_DIR:-/var/tmp/twin-slurm}"
CONF=/etc/slurm/slurm.conf
MARK="# written by plate-twin scripts/slurm-local.sh"
WAIT_S="${TWIN_SLURM_WAIT_S:-60}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"

die() { echo "slurm-local: $*" >&2; exit 1; }

install_packages() {
  local need=()
  command -v slurmctld >/dev/null 2>&1 && command -v sbatch >/dev/null 2>&1 || need+=(slurm-wlm)
  command -v munged >/dev/null 2>&1 || need+=(munge)
  if [ ${#need[@]} -gt 0 ]; then
    echo "slurm-local: installing ${need[*]}" >&2
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
  fi
}

# The node line from what slurmd itself detects (CPUs, sockets, memory).
node_line() {
  local detected
  detected=$($SUDO slurmd -C | head -1) || die "slurmd -C failed (cannot detect this node's CPUs and memory)"
  # slurmd -C names the node by hostname -s; the daemons talk over loopback.
  echo "${detected} NodeAddr=127.0.0.1 State=UNKNOWN"
}

write_conf() {
  if [ -f "$CONF" ] && ! grep -qF "$MARK" "$CONF"; then
    die "$CONF exists and was not written by this script; not touching it (move it away, or use that Slurm)"
  fi
  local host
  host=$(hostname -s)
  local tmp
  tmp=$(mktemp)
  cat >"$tmp" <<EOF
$MARK
# One node ($host), no accounting daemon, no cgroups: for tests and small studies.
ClusterName=twin-local
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/slurmctld.log
SlurmdLogFile=$DIR/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# Scheduling reacts in about a second instead of the default minute.
SchedulerParameters=defer_batch=0
MessageTimeout=10
$(node_line)
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  $SUDO mkdir -p /etc/slurm
  if ! cmp -s "$tmp" "$CONF" 2>/dev/null; then
    $SUDO cp "$tmp" "$CONF"
    $SUDO chmod 644 "$CONF"
  fi
  rm -f "$tmp"
}

alive() { # pidfile
  [ -f "$1" ] && $SUDO kill -0 "$(cat "$1" 2>/dev/null)" 2>/dev/null
}

logs() {
  for f in "$DIR"/munged.log "$DIR"/slurmctld.log "$DIR"/slurmd.log; do
    [ -f "$f" ] || continue
    echo "---- $f (last 20 lines)" >&2
    $SUDO tail -20 "$f" >&2
  done
}

node_state() {
  sinfo -h -N -o %T 2>/dev/null | head -1 | tr -d '*~#!%$@^-'
}

start_munged() {
  # A munged already running (this script's or the system's) is used as is.
  if munge -n </dev/null >/dev/null 2>&1; then return; fi
  [ -f /etc/munge/munge.key ] || $SUDO mungekey --create --keyfile=/etc/munge/munge.key
  $SUDO mkdir -p /run/munge "$DIR"
  $SUDO /usr/sbin/munged --force --pid-file="$DIR/munged.pid" --log-file="$DIR/munged.log" \
    || { logs; die "munged did not start"; }
  echo munged | $SUDO tee -a "$DIR/started" >/dev/null
}

start_daemon() { # name
  local name=$1
  if alive "$DIR/$name.pid"; then return; fi
  $SUDO "/usr/sbin/$name" || { logs; die "$name did not start"; }
  echo "$name" | $SUDO tee -a "$DIR/started" >/dev/null
}

up() {
  install_packages
  $SUDO mkdir -p "$DIR/state" "$DIR/spool"
  write_conf
  start_munged
  start_daemon slurmctld
  start_daemon slurmd
  local t=0 state=""
  while [ "$t" -lt "$WAIT_S" ]; do
    state=$(node_state || true)
    case "$state" in
      idle | mixed | allocated | completing)
        echo "slurm-local: up, node $(hostname -s) $state ($CONF, logs in $DIR)"
        return 0
        ;;
      down | drained | draining | fail)
        # A node left down by an earlier stop: it is this script's own node.
        $SUDO scontrol update nodename="$(hostname -s)" state=resume >/dev/null 2>&1 || true
        ;;
    esac
    sleep 1
    t=$((t + 1))
  done
  logs
  die "the node is not idle after ${WAIT_S} s (sinfo says: '${state:-nothing}'); the daemons' logs are above"
}

down() {
  if [ ! -f "$DIR/started" ]; then
    echo "slurm-local: nothing started by this script"
    return 0
  fi
  # Reverse start order: slurmd, slurmctld, then munged.
  for name in slurmd slurmctld munged; do
    grep -qx "$name" "$DIR/started" || continue
    if alive "$DIR/$name.pid"; then
      $SUDO kill "$(cat "$DIR/$name.pid")"
      for _ in $(seq 50); do alive "$DIR/$name.pid" || break; sleep 0.1; done
      echo "slurm-local: stopped $name"
    fi
  done
  $SUDO rm -f "$DIR/started"
}

status() {
  for name in munged slurmctld slurmd; do
    if alive "$DIR/$name.pid"; then
      echo "$name: running (pid $(cat "$DIR/$name.pid"))"
    else
      echo "$name: not running from $DIR"
    fi
  done
  if command -v sinfo >/dev/null 2>&1; then
    sinfo -N -o "%N %T %c %m" 2>&1 || true
  else
    echo "sinfo: not installed"
  fi
}

case "${1:-}" in
  up) up ;;
  down) down ;;
  status) status ;;
  *) die "usage: $0 up|down|status" ;;
esac

#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for the tests of `aurora sweep --backend slurm`.
#
#   .ci/slurm.sh start   install Slurm and munge from Debian's packages if sbatch is missing,
#                        start munged, slurmctld and slurmd, and wait until the node is up
#   .ci/slurm.sh stop    stop the daemons this script started
#
# Runs as root. Everything it writes lives under $AURORA_SLURM_DIR (/var/tmp/aurora-slurm),
# except /etc/slurm/slurm.conf (where the Slurm commands look for it), which it writes only
# when there is none or when it wrote the one there.
set -euo pipefail

state=${AURORA_SLURM_DIR:-/var/tmp/aurora-slurm}
conf=/etc/slurm/slurm.conf
marker="# written by aurora's .ci/slurm.sh"
munge_socket="$state/munge/munge.socket.2"

die() {
	echo "slurm.sh: $*" >&2
	exit 1
}

# Waits up to $1 seconds for the command after it to succeed.
wait_for() {
	local limit=$1
	shift
	local start=$SECONDS
	until "$@" >/dev/null 2>&1; do
		((SECONDS - start < limit)) || return 1
		sleep 1
	done
}

# The node answers and takes jobs (a job left running from before makes it mixed or allocated).
node_up() {
	[[ $(sinfo -h -N -o %T 2>/dev/null) =~ ^(idle|mixed|allocated|completing)$ ]]
}

# Whether the process in pid file $1 is alive.
alive() {
	[[ -s $1 ]] && kill -0 "$(cat "$1")" 2>/dev/null
}

start() {
	[[ $(id -u) == 0 ]] || die "must run as root"
	if ! command -v sbatch >/dev/null || ! command -v slurmctld >/dev/null; then
		echo "installing Slurm and munge from Debian's packages"
		apt-get update -qq
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
			slurm-wlm munge >/dev/null
	fi
	if [[ -e $conf ]] && ! grep -qxF "$marker" "$conf"; then
		die "$conf exists and was not written by this script; refusing to replace it"
	fi
	if alive "$state/run/slurmctld.pid" && alive "$state/run/slurmd.pid"; then
		echo "Slurm is already running (started by this script)"
		wait_for 60 node_up || die "the node is not up: $(sinfo -N 2>&1 | tail -n +2)"
		return
	fi
	stop_daemons
	rm -rf "$state"
	mkdir -p "$state"/{ctld,spool,log,run,munge}

	# munge: a fresh key of our own (in a private folder), its socket (in a folder everyone
	# may enter, as munged insists) and its files under $state.
	mkdir -p "$state/munge/private"
	dd if=/dev/urandom of="$state/munge/private/munge.key" bs=1024 count=1 status=none
	chown -R munge:munge "$state/munge"
	chmod 755 "$state/munge"
	chmod 700 "$state/munge/private"
	chmod 400 "$state/munge/private/munge.key"
	su -s /bin/sh munge -c "munged --key-file=$state/munge/private/munge.key --socket=$munge_socket \
		--pid-file=$state/munge/munged.pid --log-file=$state/munge/munged.log \
		--seed-file=$state/munge/private/munged.seed" ||
		die "munged did not start: $(tail -n 3 "$state/munge/munged.log" 2>/dev/null)"

	local host cpus memory
	host=$(hostname -s)
	cpus=$(nproc)
	# A little under the machine's memory, so that slurmd does not drain the node.
	memory=$(free -m | awk '/^Mem:/ { print int($2 * 0.9) }')
	mkdir -p /etc/slurm
	cat >"$conf" <<EOF
$marker
ClusterName=aurora-ci
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$munge_socket
CredType=cred/munge
StateSaveLocation=$state/ctld
SlurmdSpoolDir=$state/spool
SlurmctldPidFile=$state/run/slurmctld.pid
SlurmdPidFile=$state/run/slurmd.pid
SlurmctldLogFile=$state/log/slurmctld.log
SlurmdLogFile=$state/log/slurmd.log
# No cgroups: plain process tracking, no task binding, no accounting.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
# Requeued jobs may run again; a restarted node comes back by itself.
JobRequeue=1
ReturnToService=2
# Short timers, so that a test's array tasks start and finish promptly.
SchedulerParameters=sched_interval=2
MinJobAge=300
KillWait=10
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=$host CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
	slurmctld -i || die "slurmctld did not start: $(tail -n 3 "$state/log/slurmctld.log")"
	slurmd || die "slurmd did not start: $(tail -n 3 "$state/log/slurmd.log")"
	wait_for 60 node_up || die "the node did not come up within 60 s: $(sinfo -N 2>&1 | tail -n +2); see $state/log"
	echo "Slurm $(sinfo -V | cut -d' ' -f2) is up: node $host, $cpus CPUs, partition debug"
}

# Stops the daemons whose pid files are under $state, each by its process id.
stop_daemons() {
	local pidfile pid
	for pidfile in "$state/run/slurmd.pid" "$state/run/slurmctld.pid" "$state/munge/munged.pid"; do
		alive "$pidfile" || continue
		pid=$(cat "$pidfile")
		kill "$pid"
		wait_for 30 bash -c "! kill -0 $pid" || kill -KILL "$pid" 2>/dev/null || true
	done
}

stop() {
	# Jobs still running would outlive slurmd; cancel them first.
	if alive "$state/run/slurmctld.pid"; then
		scancel --full --state=RUNNING --user=root 2>/dev/null || true
		scancel --user=root 2>/dev/null || true
	fi
	stop_daemons
	if [[ -e $conf ]] && grep -qxF "$marker" "$conf"; then
		rm -f "$conf"
	fi
	echo "Slurm stopped"
}

case ${1:-} in
start) start ;;
stop) stop ;;
*) die "usage: $0 start|stop" ;;
esac

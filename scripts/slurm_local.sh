#!/usr/bin/env bash
# A single-node Slurm cluster on this machine (Debian slurm-wlm + munge: one slurmctld and one
# slurmd on 127.0.0.1), a 4-job sweep through hydra/launcher=slurm (submitit) on it, and every
# daemon stopped by its PID at the end -- the stand-in for a real Slurm cluster (docs/sweeps.md,
# "Running on a cluster"). Run as root (slurmd must be); needs `apt-get install -y slurm-wlm munge`.
#
#   scripts/slurm_local.sh [WORKDIR]        (default: a new /tmp/hopper_slurm.XXXXXX)
#
# The sweep (agent=tabular on the 6x6 test map, one job per config of the slurm_demo group written
# below):
#   job 0 bad_map    a ragged map file: the job fails on bad input (failed.json), the others go on;
#   job 1 seed0, job 2 seed1   complete;
#   job 3 preempted  once it trains, `scancel --signal=TERM <array>_3`: it stops with a resumable
#                    checkpoint (interrupted.json) and the sweep finishes;
# then the same sweep again with resume=true: job 3 continues from its checkpoint to the end,
# finished jobs are left as they are, job 0 fails again. Exit 0 when all of that happened.
# Environment: FRAMES (per job, default 100000), SLURMCTLD_PORT / SLURMD_PORT (16817 / 16818).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
PY=${PY:-$REPO/.venv/bin/python}
WORK=${1:-$(mktemp -d /tmp/hopper_slurm.XXXXXX)}
mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
FRAMES=${FRAMES:-100000}
CTLD_PORT=${SLURMCTLD_PORT:-16817}
SLURMD_PORT=${SLURMD_PORT:-16818}
HOST=$(hostname -s)

log() { echo "[slurm_local $(date -u +%H:%M:%S)] $*"; }
die() { echo "error: $*" >&2; exit 2; }

for b in munged slurmctld slurmd sbatch squeue scancel sinfo; do
  command -v "$b" >/dev/null || die "$b not found: apt-get install -y slurm-wlm munge"
done
[ "$(id -u)" = 0 ] || die "run as root (slurmd runs jobs as their users)"

ETC=$WORK/etc STATE=$WORK/state SPOOL=$WORK/spool LOGS=$WORK/log RUNDIR=$WORK/run
mkdir -p "$ETC" "$STATE" "$SPOOL" "$LOGS" "$RUNDIR"
MUNGE_PID="" CTLD_PID="" SLURMD_PID=""

alive() {  # a process that runs (a zombie does not: this machine's PID 1 may never reap it)
  [ -n "$1" ] && [ -r "/proc/$1/stat" ] && ! awk '{ exit ($3 == "Z") ? 0 : 1 }' "/proc/$1/stat" 2>/dev/null
}

stop_pid() {  # stop_pid NAME PID: SIGTERM, wait up to 20 s, then SIGKILL
  local name=$1 pid=$2
  alive "$pid" || return 0
  log "stopping $name: kill -TERM $pid"
  kill -TERM "$pid"
  for _ in $(seq 40); do alive "$pid" || return 0; sleep 0.5; done
  log "$name ($pid) ignored SIGTERM for 20 s: kill -KILL $pid"
  kill -KILL "$pid" 2>/dev/null || true
}

STEPD_BEFORE=" $( (pgrep -x slurmstepd || true) | tr '\n' ' ') "   # (none expected) not ours: never touched

cleanup() {
  local rc=$? p left=""
  [ -n "${DRIVER_PID:-}" ] && stop_pid "sweep driver" "$DRIVER_PID"
  # The driver returns once every job wrote its result; Slurm completes the jobs (step and batch
  # script ends reported by slurmstepd) a moment later. Stopping slurmd before that strands the
  # slurmstepd processes, retrying to report to a controller that is gone.
  if [ -n "$CTLD_PID" ]; then
    for _ in $(seq 60); do [ -z "$(squeue -h 2>/dev/null)" ] && break; sleep 1; done
    [ -z "$(squeue -h 2>/dev/null)" ] || { log "jobs still queued at the end:"; squeue; scancel --full --user=root || true; sleep 3; }
  fi
  stop_pid slurmd "$SLURMD_PID"
  stop_pid slurmctld "$CTLD_PID"
  stop_pid munged "$MUNGE_PID"
  for p in $(pgrep -x slurmstepd || true); do
    alive "$p" || continue
    case "$STEPD_BEFORE" in *" $p "*) ;; *) stop_pid slurmstepd "$p"; left="$left $p";; esac
  done
  [ -z "$left" ] || { log "slurmstepd processes were left behind:$left (stopped by PID)"; rc=1; }
  left=$(pgrep -f -- "$ETC/slurm.conf" || true)
  [ -z "$left" ] || { log "left behind: $left"; rc=1; }
  ! alive "$MUNGE_PID" || { log "munged $MUNGE_PID still runs"; rc=1; }
  log "daemons stopped; no slurm process of this cluster is left"
  exit $rc
}
trap cleanup EXIT

# -- munge: the key, and a munged of our own unless one runs already --------------------------
if [ ! -s /etc/munge/munge.key ]; then
  log "creating /etc/munge/munge.key"
  mungekey --create --keyfile=/etc/munge/munge.key
  chown munge:munge /etc/munge/munge.key && chmod 600 /etc/munge/munge.key
fi
if pgrep -x munged >/dev/null; then
  log "munged already runs (PID $(pgrep -x munged | head -1)); using it, not stopping it"
else
  mkdir -p /run/munge /var/lib/munge /var/log/munge
  chown munge:munge /run/munge /var/lib/munge /var/log/munge
  runuser -u munge -- munged --pid-file=/run/munge/munged.pid
  MUNGE_PID=$(cat /run/munge/munged.pid)
  log "munged started: PID $MUNGE_PID"
fi
munge -n | unmunge >/dev/null || die "munge does not work (munge -n | unmunge failed)"

# -- slurm.conf ---------------------------------------------------------------------------------
MEM_MB=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))
CPUS=$(nproc)
cat >"$ETC/slurm.conf" <<EOF
ClusterName=hopper
SlurmctldHost=$HOST
SlurmctldAddr=127.0.0.1
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
JobAcctGatherType=jobacct_gather/none
ReturnToService=2
StateSaveLocation=$STATE
SlurmdSpoolDir=$SPOOL
SlurmctldPidFile=$RUNDIR/slurmctld.pid
SlurmdPidFile=$RUNDIR/slurmd.pid
SlurmctldLogFile=$LOGS/slurmctld.log
SlurmdLogFile=$LOGS/slurmd.log
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=cpu Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
cat >"$ETC/cgroup.conf" <<EOF
CgroupPlugin=cgroup/v1
IgnoreSystemd=yes
EOF
export SLURM_CONF=$ETC/slurm.conf

slurmctld -f "$SLURM_CONF"
for _ in $(seq 40); do [ -s "$RUNDIR/slurmctld.pid" ] && break; sleep 0.25; done
CTLD_PID=$(cat "$RUNDIR/slurmctld.pid")
slurmd -f "$SLURM_CONF"
for _ in $(seq 40); do [ -s "$RUNDIR/slurmd.pid" ] && break; sleep 0.25; done
SLURMD_PID=$(cat "$RUNDIR/slurmd.pid")
log "slurmctld PID $CTLD_PID (127.0.0.1:$CTLD_PORT), slurmd PID $SLURMD_PID (127.0.0.1:$SLURMD_PORT), SLURM_CONF=$SLURM_CONF"
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -qx idle && break
  sleep 1
done
sinfo
sinfo -h -o %T | grep -qx idle || die "the node never became idle (see $LOGS)"

# -- the sweep's four jobs ------------------------------------------------------------------------
mkdir -p "$WORK/maps" "$WORK/conf/slurm_demo"
cp tests/data/detour6.csv "$WORK/maps/detour6.csv"
printf '0,0,0,0,0,0\n0,0,0\n' >"$WORK/maps/bad_map.csv"    # ragged: bad input
job_conf() {  # job_conf NAME MAP SEED
  cat >"$WORK/conf/slurm_demo/$1.yaml" <<EOF
# @package _global_
defaults:
  - override /terrain: file
terrain: {path: $WORK/maps/$2, start: [0, 5], goal: [0, 0]}
seed: $3
EOF
}
job_conf bad_map bad_map.csv 0
job_conf seed0 detour6.csv 0
job_conf seed1 detour6.csv 1
job_conf preempted detour6.csv 2
SWEEP=$WORK/sweep
# eval.stop_rule=stable with stop_when_stable=0: every job runs its $FRAMES frames. agent=tabular's
# default fixed-point rule ends a job on this 6x6 map after ~2 000 frames, sooner than the
# pre-emption below can reach job 3 (it raced and lost in CI once).
ARGS=(-m hydra/launcher=slurm hydra.launcher.partition=cpu hydra.launcher.timeout_min=20 hydra.launcher.mem_gb=2
      "hydra.searchpath=[file://$WORK/conf]" +slurm_demo=bad_map,seed0,seed1,preempted
      agent=tabular env.num_envs=64 eval.every_frames=1024 agent.batch_size=256 replay.size=20000
      eval.stop_when_stable=0 eval.stop_rule=stable "collector.total_frames=$FRAMES" progress=false "hydra.sweep.dir=$SWEEP")
log "sweep: python -m hopper_rl.run ${ARGS[*]}"
t0=$(date +%s)
"$PY" -m hopper_rl.run "${ARGS[@]}" >"$WORK/sweep1.log" 2>&1 &
DRIVER_PID=$!

# Pre-empt job 3 once it has logged 50 episodes.
ARRAY="" preempted=0
for _ in $(seq 600); do
  alive "$DRIVER_PID" || break
  [ -n "$ARRAY" ] || ARRAY=$(squeue -h -r -o %i 2>/dev/null | sed -n 's/_3$//p' | head -1)
  rows=0
  [ -f "$SWEEP/3/episodes.csv" ] && rows=$(( $(wc -l <"$SWEEP/3/episodes.csv") - 1 ))
  if [ -n "$ARRAY" ] && [ "$rows" -ge 50 ]; then
    log "squeue:"; squeue -r -o "%.10i %.12j %.9T %.10M %R"
    log "job 3 (${ARRAY}_3) has logged $rows episodes: scancel --signal=TERM ${ARRAY}_3"
    scancel --signal=TERM "${ARRAY}_3"
    preempted=1
    break
  fi
  sleep 0.5
done
[ "$preempted" = 1 ] || { cat "$WORK/sweep1.log"; die "job 3 was never seen running"; }
rc1=0; wait "$DRIVER_PID" || rc1=$?; DRIVER_PID=""
log "first sweep ended after $(( $(date +%s) - t0 )) s with exit status $rc1; its last lines:"
grep -v -e "Bypassing sacct error" -e "accounting storage is disabled" "$WORK/sweep1.log" | tail -n 6
for i in 0 1 2 3; do
  d=$SWEEP/$i
  if [ -f "$d/summary.json" ]; then state="finished: $(tr -d '\n ' <"$d/summary.json" | grep -o '"frames":[0-9]*' | head -1)"
  elif [ -f "$d/failed.json" ]; then state="failed: $(tr -d '\n' <"$d/failed.json")"
  elif [ -f "$d/interrupted.json" ]; then state="interrupted: $(tr -d '\n' <"$d/interrupted.json")"
  else state="no outputs"; fi
  log "job $i: $state"
done
[ -f "$SWEEP/3/interrupted.json" ] && [ -f "$SWEEP/3/checkpoint.pt" ] && [ ! -f "$SWEEP/3/summary.json" ] \
  || die "job 3 did not stop with a checkpoint"
log "preempted: job 3 stopped by SIGTERM with a checkpoint ($(grep -o '"frames": [0-9]*' "$SWEEP/3/interrupted.json"))"

log "resume: the same sweep with resume=true"
t1=$(date +%s)
rc2=0; "$PY" -m hopper_rl.run "${ARGS[@]}" resume=true >"$WORK/sweep2.log" 2>&1 || rc2=$?
log "resumed sweep ended after $(( $(date +%s) - t1 )) s with exit status $rc2; its last lines:"
grep -v -e "Bypassing sacct error" -e "accounting storage is disabled" "$WORK/sweep2.log" | tail -n 6
"$PY" - "$SWEEP" <<'EOF'
import json, pathlib, sys
sweep = pathlib.Path(sys.argv[1])
for i in range(4):
    d = sweep / str(i)
    if (d / "summary.json").is_file():
        s = json.loads((d / "summary.json").read_text())
        print(f"  job {i}: seed {s['seed']}  frames {s['frames']}  episodes {s['episodes']}  optimal {s['optimal']}  "
              f"resumes {s['resumes']}  greedy energy {s['greedy']['energy']} (oracle {s['oracle']['min_energy']})")
    else:
        print(f"  job {i}: {json.loads((d / 'failed.json').read_text())['error']}")
EOF
log "sacct warnings (no slurmdbd here): $(grep -c 'Bypassing sacct error' "$WORK/sweep1.log" "$WORK/sweep2.log" | tr '\n' ' ')"
ok=1
[ -f "$SWEEP/0/failed.json" ] || ok=0
for i in 1 2 3; do [ -f "$SWEEP/$i/summary.json" ] || ok=0; done
[ "$rc2" = 2 ] || ok=0   # job 0's bad map makes the sweep exit 2
[ "$ok" = 1 ] || die "the sweep did not end as expected (see $WORK/sweep1.log, $WORK/sweep2.log)"
log "done: job 0 failed on its bad map, jobs 1-2 completed, job 3 was pre-empted and resumed to the end"

#!/usr/bin/env bash
# A Ray "cluster" of one head node on this machine, a sweep onto it through
# hydra/launcher=ray_cluster, and the head stopped by its PID afterwards -- the stand-in for a real
# Ray cluster (docs/sweeps.md, "Running on a cluster").
#
#   scripts/ray_head_local.sh [HYDRA OVERRIDES...]        e.g.  agent=tabular terrain=B seed=0,1
#
# `ray start --block` keeps one foreground process that owns the head's daemons (GCS, raylet,
# workers) and takes them all down when it gets SIGTERM: that PID is the one thing to stop, and
# `ray stop` (which stops every Ray process of the machine, other users' included) is not needed.
# The head's own temp dir makes its processes recognisable, to check that none is left behind.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
RAY=$(dirname "$PY")/ray
PORT=${RAY_PORT:-6380}
TMP=$(mktemp -d /tmp/hopper_ray.XXXXXX)
SWEEP_DIR=${SWEEP_DIR:-$TMP/sweep}
# Ray 2.60 starts a head with token authentication (token in ~/.ray/auth_token); the CLI and the
# sweep's driver must then say they use it, or `ray status`/`ray.init` are refused.
export RAY_AUTH_MODE=${RAY_AUTH_MODE:-token}

log() { echo "[ray_head_local $(date -u +%H:%M:%S)] $*"; }

"$RAY" start --head --block --port="$PORT" --node-ip-address=127.0.0.1 --num-cpus=2 \
    --include-dashboard=false --disable-usage-stats --temp-dir="$TMP" >"$TMP/head.log" 2>&1 &
HEAD_PID=$!
log "ray head started: PID $HEAD_PID, 127.0.0.1:$PORT, temp dir $TMP"

descendants() {  # every process below PID $1 (the head's daemons, and the raylet's workers)
  local c
  for c in $(pgrep -P "$1" || true); do echo "$c"; descendants "$c"; done
}

stop_head() {
  # The head's processes: below the `ray start` process, or naming its temp dir (daemons that
  # detached). Workers (`ray::IDLE`, `ray::_run_job`) notice their raylet's end and exit soon after.
  local pids p alive
  pids="$(descendants "$HEAD_PID") $(pgrep -f -- "$TMP" || true)"
  if kill -0 "$HEAD_PID" 2>/dev/null; then
    log "stopping the ray head: kill -TERM $HEAD_PID"
    kill -TERM "$HEAD_PID"
    wait "$HEAD_PID" 2>/dev/null || true
  fi
  for _ in $(seq 20); do
    alive=""
    for p in $pids; do kill -0 "$p" 2>/dev/null && alive="$alive $p"; done
    [ -z "$alive" ] && break
    sleep 1
  done
  if [ -n "$alive" ]; then
    log "left behind 20 s after the head stopped:$alive; kill -TERM by PID"
    for p in $alive; do kill -TERM "$p" 2>/dev/null || true; done
    sleep 3
    for p in $alive; do kill -0 "$p" 2>/dev/null && { log "still running: $p"; exit 1; }; done
  fi
  log "no process of this ray head is left (checked $(echo $pids | wc -w) PIDs)"
}
trap stop_head EXIT

for _ in $(seq 60); do
  if "$RAY" status --address="127.0.0.1:$PORT" >/dev/null 2>&1; then break; fi
  kill -0 "$HEAD_PID" 2>/dev/null || { log "the ray head exited:"; cat "$TMP/head.log"; exit 1; }
  sleep 1
done
"$RAY" status --address="127.0.0.1:$PORT" | sed -n "1,20p" || true   # informative only

log "sweep onto it: hopper_rl.run -m hydra/launcher=ray_cluster $*"
start=$(date +%s)
rc=0
"$PY" -m hopper_rl.run -m hydra/launcher=ray_cluster "hydra.launcher.ray.init.address=127.0.0.1:$PORT" \
    "hydra.sweep.dir=$SWEEP_DIR" "$@" || rc=$?
log "sweep exit status $rc after $(( $(date +%s) - start )) s; outputs in $SWEEP_DIR"
for s in "$SWEEP_DIR"/*/summary.json; do
  [ -f "$s" ] && log "$(dirname "$s"): $("$PY" -c 'import json, sys; s = json.load(open(sys.argv[1])); print("seed", s["seed"], "frames", s["frames"], "optimal", s["optimal"])' "$s")"
done
exit $rc

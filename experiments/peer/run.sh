#!/usr/bin/env bash
# Issue 22 §3: SB3 DQN (paper settings, its own uniform replay and Huber loss) on the independent
# env at the full budget. One process at a time, seeds in sequence: each finished seed appends one
# JSON row, so a stopped run keeps what it finished. Stages: 200k (5 seeds x 200 000 frames on
# discrete and B), 1m (2 seeds x 1 000 000 frames on B), all (both, in that order).
#   PY=.venv/bin/python nice -n 15 bash experiments/peer/run.sh all
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-python}
RES=benchmarks/results
stage=${1:?usage: run.sh 200k|1m|all}
case $stage in 200k|1m|all) ;; *) echo "error: stage must be 200k, 1m or all, got '$stage'" >&2; exit 2 ;; esac
peer() { "$PY" benchmarks/peers/sb3_dqn.py --env independent --until budget --eval-every 1000 "$@"; }
# A seed whose row is already in its file is skipped, so a stopped run is resumed by rerunning.
have() {  # have MAP FRAMES SEED FILE
  [[ -f $4 ]] && "$PY" -c 'import json, sys; m, f, s, p = sys.argv[1:]; sys.exit(0 if any(
    (r["kind"], r["env"], r["terrain"], r["max_frames"], r["seed"]) == ("budget", "independent", m, int(f), int(s))
    for r in map(json.loads, open(p))) else 1)' "$@"
}
if [[ $stage == 200k || $stage == all ]]; then
  # Seed-major (discrete 0, B 0, discrete 1, ...): a run cut short leaves both maps with as many
  # seeds. Every seed is its own process and seeds its own RNGs, so the order changes no result.
  for seed in 0 1 2 3 4; do
    for map in discrete B; do
      have "$map" 200000 "$seed" "$RES/sb3_peer_full.jsonl" && continue
      peer --terrain "$map" --max-frames 200000 --seeds "$seed" --out "$RES/sb3_peer_full.jsonl"
    done
  done
fi
if [[ $stage == 1m || $stage == all ]]; then
  for seed in 0 1; do
    have B 1000000 "$seed" "$RES/sb3_peer_1m.jsonl" && continue
    peer --terrain B --max-frames 1000000 --seeds "$seed" --out "$RES/sb3_peer_1m.jsonl"
  done
fi

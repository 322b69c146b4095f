#!/usr/bin/env bash
# The runs every table in experiments/ is built from, all on one commit of the engine, then the
# build (experiments/build.py: results, READMEs, the overview, VERDICT.md's numbers).
#   PY=.venv/bin/python nice -n 19 bash experiments/protocol/run_all.sh [OUT]
# OUT (default multirun/final) gets paper200k/, tabular/, discrete_paper/, long1m/ and commit.txt. A sweep whose
# directory already holds summary.json files for all its jobs is not run again.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-python}
OUT=${1:-multirun/final}
EXPS=discrete,terrainA,terrainB,perturb1pct,perturb2pct,perturb3pct,perturb4pct
mkdir -p "$OUT"
git rev-parse HEAD > "$OUT/commit.txt"
done_jobs() { find "$1" -name summary.json 2>/dev/null | wc -l; }
run() {  # run DIR JOBS ARGS...
  local dir=$1 jobs=$2; shift 2
  if [[ $(done_jobs "$OUT/$dir") -ge $jobs ]]; then echo "$dir: $jobs jobs done, skipped"; return; fi
  local t0=$SECONDS
  "$PY" -m hopper_rl.run -m "$@" progress=false record.mode=off hydra/launcher=vectorized \
      hydra.launcher.processes=1 "hydra.sweep.dir=$OUT/$dir"
  echo "$dir: $((SECONDS - t0)) s wall" | tee -a "$OUT/walls.txt"
}
run paper200k 70 "+exp=$EXPS" 'seed=range(10)'
run tabular 21 "+exp=$EXPS" agent=tabular seed=0,1,2 collector.total_frames=1048576
run discrete_paper 10 +exp=discrete_paper 'seed=range(10)'
run long1m 10 +exp=terrainB collector.total_frames=1000000 'seed=range(10)'
"$PY" experiments/build.py "$OUT/paper200k" "$OUT/tabular" "$OUT/discrete_paper" "$OUT/long1m"

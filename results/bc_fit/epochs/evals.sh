#!/usr/bin/env bash
# Evaluate each stage of chain.sh (seed $1, epoch counts $2) as it lands: test seeds 1000-1049, 50 per
# scenario, $3 workers (default 1).
#   seed 1: RUN_ROOT=/work/main/runs/epochs bash evals.sh 1 "40 60 80" 1
#   seed 2: bash evals.sh 2 60 2
S=$1; EPOCHS=$2; WORKERS=${3:-1}
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=${RUN_ROOT:-/work/main/runs/epochs_s$S}
for E in $EPOCHS; do
  while [ ! -f $R/bc_e$E.end ]; do sleep 30; done
  [ -f $R/eval_e$E.json ] && continue
  date +%s > $R/eval_e$E.start
  expertad-eval-env --checkpoint $R/epoch$E.pt --labels expert-ads-v3-s$S:bc-e$E --episodes 50 --seed 1000 --workers $WORKERS \
    --json $R/eval_e$E.json --markdown $R/eval_e$E.md > $R/eval_e$E.log 2>&1
  date +%s > $R/eval_e$E.end
done

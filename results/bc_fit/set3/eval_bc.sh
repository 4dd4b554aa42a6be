#!/usr/bin/env bash
# evaluate the BC checkpoint (before DAgger) of seed $1 on the test seeds, 2 workers
S=$1
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/v4
date +%s > $R/eval_bc_s$S.start
expertad-eval-env --checkpoint $R/expert-ads-s$S/checkpoints/dagger_check_0.pt --labels expert-ads-v4-s$S:bc \
  --episodes 50 --seed 1000 --workers 2 --json $R/eval_bc_s$S.json --markdown $R/eval_bc_s$S.md > $R/eval_bc_s$S.log 2>&1
date +%s > $R/eval_bc_s$S.end

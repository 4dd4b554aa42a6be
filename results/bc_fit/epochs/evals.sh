#!/usr/bin/env bash
# evaluate each stage of runs/epochs as it lands (test seeds 1000-1049, 50 per scenario, 1 worker)
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/epochs
for E in 40 60 80; do
  while [ ! -f $R/bc_e$E.end ]; do sleep 30; done
  [ -f $R/eval_e$E.json ] && continue
  date +%s > $R/eval_e$E.start
  expertad-eval-env --checkpoint $R/epoch$E.pt --labels expert-ads-v3-s1:bc-e$E --episodes 50 --seed 1000 --workers 1 \
    --json $R/eval_e$E.json --markdown $R/eval_e$E.md > $R/eval_e$E.log 2>&1
  date +%s > $R/eval_e$E.end
done

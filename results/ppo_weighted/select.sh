#!/usr/bin/env bash
# Issue 13: the shipped checkpoints/expert-ads.pt against the weighted fine-tune's best.pt on seeds that no run
# has used (3000-3049, 50 per scenario): the choice to ship is not made on the test seeds. Frozen worktree /work/wt_s9.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
R=/work/main/runs/pppw; OUT=/work/main/results/ppo_weighted
date +%s > $R/select.start
expertad-eval-env --checkpoint /work/wt_s9/checkpoints/expert-ads.pt $R/ppo-s1/checkpoints/best.pt \
  --labels expert-ads-shipped expert-ads:weighted-best-s1 --episodes 50 --seed 3000 --workers 2 \
  --json $OUT/select_s3000.json --markdown $OUT/select_s3000.md > $R/select.log 2>&1
python -m trainers.evaluation.compare $OUT/select_s3000.json --pair expert-ads-shipped expert-ads:weighted-best-s1 \
  --markdown $OUT/pairs_select_s3000.md --json $OUT/pairs_select_s3000.json
date +%s > $R/select.end

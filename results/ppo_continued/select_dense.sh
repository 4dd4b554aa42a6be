#!/usr/bin/env bash
# Issue 13: the DenseADS continuation's best.pt (by its 4-episode selection evaluations) and last.pt, on seeds
# neither training, selection nor test used (3000-3049, 50 per scenario): the choice between them, made before
# looking at the test seeds again. Frozen worktree /work/wt_s7.
cd /work/wt_s7 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_s7
R=/work/main/runs/cont; OUT=/work/main/results/ppo_continued
date +%s > $R/select_dense.start
expertad-eval-env --checkpoint $R/dense-ads-s1-ppo/checkpoints/best.pt $R/dense-ads-s1-ppo/checkpoints/last.pt \
  --labels dense-best dense-last --episodes 50 --seed 3000 --workers 2 \
  --json $OUT/dense_select_s3000.json --markdown $OUT/dense_select_s3000.md > $R/select_dense.log 2>&1
date +%s > $R/select_dense.end

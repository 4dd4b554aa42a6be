#!/usr/bin/env bash
# The rest of chain.sh for seed $1 without its PPO (no time left in this session for it): wait for the BC run, then
# evaluate its BC and BC+DAgger checkpoints on the test seeds.
S=$1; R=/work/main/runs/v2
while pgrep -f "run_dir=$R/expert-ads-s$S " > /dev/null; do sleep 15; done
date +%s > $R/bc_s$S.end
cd /work/wt_v2 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_v2
date +%s > $R/eval_s$S.start
expertad-eval-env --checkpoint $R/expert-ads-s$S/checkpoints/dagger_check_0.pt $R/expert-ads-s$S/checkpoints/dagger_check_4.pt \
  --labels expert-ads-v2-s$S:bc expert-ads-v2-s$S:bc+dagger --episodes 50 --seed 1000 --workers 1 \
  --json $R/eval_s$S.json --markdown $R/eval_s$S.md > $R/eval_s$S.log 2>&1
date +%s > $R/eval_s$S.end

#!/usr/bin/env bash
# Issue 13: the all-scenario PPO gives each scenario an eighth of its frames; intersection alone, with all of
# them, went 40 -> 16 % (results/intersection_ppo). Here the shipped checkpoints/expert-ads.pt is fine-tuned
# over a weighted mixture: 16 env slots (2 workers x 8), every scenario once plus intersection 5 more times,
# merge, roundabout and two-way once more each (intersection 6/16 of the frames; those three 2/16), otherwise
# recipe=ppo_all_scenarios_teacher (as results/ppo_continued, which ran the uniform mixture), 65 536 frames,
# seed 1; then best.pt and last.pt on the test seeds 1000-1049 (50 per scenario), paired with the shipped file.
# Frozen worktree /work/wt_s9.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
S=${1:-1}; F=${2:-65536}; R=/work/main/runs/pppw; OUT=/work/main/results/ppo_weighted; mkdir -p $R
MIX="[highway,highway-dense,merge,roundabout,intersection,exit,two-way,emergency-brake,intersection,intersection,intersection,intersection,intersection,merge,roundabout,two-way]"
SHIPPED=/work/main/results/hd_rule_where_safe_students/shipped.json  # checkpoints/expert-ads.pt, today's definitions
while [ -n "$WAIT_FOR" ] && [ ! -f "$WAIT_FOR" ]; do sleep 20; done
if [ ! -f $R/ppo_s$S.end ]; then
  date +%s > $R/ppo_s$S.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher init=/work/wt_s9/checkpoints/expert-ads.pt \
    "env.scenarios=$MIX" "logger.eval_scenarios=[highway,highway-dense,merge,roundabout,intersection,exit,two-way,emergency-brake]" \
    collector.num_workers=2 collector.envs_per_worker=8 train.total_frames=$F seed=$S \
    run_dir=$R/ppo-s$S num_threads=1 logger.progress_bar=false > $R/ppo_s$S.log 2>&1
  echo $? > $R/ppo_s$S.rc; date +%s > $R/ppo_s$S.end
fi
if [ ! -f $OUT/eval_s$S.json ]; then
  date +%s > $R/eval_s$S.start
  expertad-eval-env --checkpoint $R/ppo-s$S/checkpoints/best.pt $R/ppo-s$S/checkpoints/last.pt \
    --labels expert-ads:weighted-best-s$S expert-ads:weighted-last-s$S --episodes 50 --seed 1000 --workers 2 \
    --json $OUT/eval_s$S.json --markdown $OUT/eval_s$S.md > $R/eval_s$S.log 2>&1
  date +%s > $R/eval_s$S.end
fi
[ -f $OUT/pairs_s$S.json ] || python -m trainers.evaluation.compare $SHIPPED $OUT/eval_s$S.json \
  --pair expert-ads-shipped expert-ads:weighted-best-s$S --pair expert-ads-shipped expert-ads:weighted-last-s$S \
  --markdown $OUT/pairs_s$S.md --json $OUT/pairs_s$S.json
date +%s > $R/all_s$S.end

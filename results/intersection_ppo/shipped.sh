#!/usr/bin/env bash
# Issue 13: is it the frames or the start? ppo.sh's PPO on intersection alone (32 768 frames), started from the
# shipped checkpoints/expert-ads.pt (no turn intent in its observation, the expert with its token MLP, BC on
# 50 intersection episodes of 500) instead of the 1 000-episode intent student; then last.pt on the test seeds
# 1000-1049, paired with the shipped file on the same seeds. Frozen worktree /work/wt_s9.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
S=${1:-1}; R=/work/main/runs/ippo; OUT=/work/main/results/intersection_ppo
if [ ! -f $R/shipped_s$S.end ]; then
  date +%s > $R/shipped_s$S.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher init=/work/wt_s9/checkpoints/expert-ads.pt \
    "env.scenarios=[intersection]" train.total_frames=32768 seed=$S run_dir=$R/shipped-s$S num_threads=1 \
    logger.progress_bar=false > $R/shipped_s$S.log 2>&1
  echo $? > $R/shipped_s$S.rc; date +%s > $R/shipped_s$S.end
fi
[ -f $OUT/shipped_last_s$S.json ] || expertad-eval-env --checkpoint $R/shipped-s$S/checkpoints/last.pt \
  --labels expert-ads:int-ppo-last-s$S --scenarios intersection --episodes 50 --seed 1000 --workers 1 \
  --json $OUT/shipped_last_s$S.json --markdown $OUT/shipped_last_s$S.md > $R/eval_shipped_s$S.log 2>&1
# the shipped file on intersection alone (compare joins evaluations of the same scenarios only)
[ -f $OUT/shipped_int.json ] || expertad-eval-env --checkpoint /work/wt_s9/checkpoints/expert-ads.pt --labels expert-ads-shipped \
  --scenarios intersection --episodes 50 --seed 1000 --workers 2 --json $OUT/shipped_int.json --markdown $OUT/shipped_int.md
[ -f $OUT/pairs_shipped_s$S.json ] || python -m trainers.evaluation.compare $OUT/shipped_int.json $OUT/shipped_last_s$S.json \
  --pair expert-ads-shipped expert-ads:int-ppo-last-s$S --markdown $OUT/pairs_shipped_s$S.md --json $OUT/pairs_shipped_s$S.json
date +%s > $R/shipped_all_s$S.end

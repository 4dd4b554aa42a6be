#!/usr/bin/env bash
# Issue 13: ppo.sh's seed-$1 run continued to $2 frames (default 65 536): a copy of its run directory resumed
# with a larger train.total_frames (reset_at_each_iter: the resumed run repeats an uninterrupted one; no
# schedule depends on total_frames, anneal_lr is off), then last.pt on the test seeds 1000-1049, paired with
# the BC student and with the 32 768-frame last.pt. Frozen worktree /work/wt_s9.
. /work/main/.venv/bin/activate
cd /work/wt_s9; export PYTHONPATH=/work/wt_s9
S=${1:-1}; F=${2:-65536}; K=$((F / 1024))k; R=/work/main/runs/ippo; OUT=/work/main/results/intersection_ppo
BASE=/work/main/results/intersection_hidden_state; BC=/work/main/runs/scaling/intent1000-s$S/checkpoints/last.pt
while [ -n "$WAIT_FOR" ] && [ ! -f $R/$WAIT_FOR ]; do sleep 20; done
if [ ! -f $R/ppo${K}_s$S.end ]; then
  [ -d $R/ppo$K-s$S ] || cp -r $R/ppo-s$S $R/ppo$K-s$S
  date +%s > $R/ppo${K}_s$S.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher init=$BC "env.scenarios=[intersection]" \
    train.total_frames=$F seed=$S run_dir=$R/ppo$K-s$S num_threads=1 logger.progress_bar=false > $R/ppo${K}_s$S.log 2>&1
  echo $? > $R/ppo${K}_s$S.rc; date +%s > $R/ppo${K}_s$S.end
fi
if [ ! -f $OUT/ppo${K}_last_s$S.json ]; then
  expertad-eval-env --checkpoint $R/ppo$K-s$S/checkpoints/last.pt --labels int-only-intent1000-ppo$K-last-s$S \
    --scenarios intersection --episodes 50 --seed 1000 --workers 1 --json $OUT/ppo${K}_last_s$S.json \
    --markdown $OUT/ppo${K}_last_s$S.md > $R/eval${K}_s$S.log 2>&1
fi
[ -f $OUT/pairs${K}_last_s$S.json ] || python -m trainers.evaluation.compare $BASE/intent1000_s$S.json $OUT/ppo_last_s$S.json \
  $OUT/ppo${K}_last_s$S.json --pair int-only-intent1000-s$S int-only-intent1000-ppo$K-last-s$S \
  --pair int-only-intent1000-ppo-last-s$S int-only-intent1000-ppo$K-last-s$S \
  --markdown $OUT/pairs${K}_last_s$S.md --json $OUT/pairs${K}_last_s$S.json
date +%s > $R/ppo${K}_all_s$S.end

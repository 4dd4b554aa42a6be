#!/usr/bin/env bash
# Issue 13: PPO 32 768 frames of recipe=ppo_all_scenarios_teacher (as results/training_seeds/v3/ppo.sh), seed $1,
# from dagger.sh's best.pt (the closed-loop check's choice), frozen worktree /work/wt_s5 (f05166b); then the test seeds.
S=$1
cd /work/wt_s5 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s5
R=/work/main/runs/hdrws; OUT=/work/main/results/hd_rule_where_safe_students
if [ ! -f $R/ppo_s$S.end ]; then
  date +%s > $R/ppo_s$S.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=32768 seed=$S num_threads=1 \
    init=$R/all8-s$S-dagger/checkpoints/best.pt run_dir=$R/all8-s$S-ppo logger.progress_bar=false > $R/ppo_s$S.log 2>&1
  echo $? > $R/ppo_s$S.rc; date +%s > $R/ppo_s$S.end
fi
date +%s > $R/eval_ppo_s$S.start
expertad-eval-env --checkpoint $R/all8-s$S-ppo/checkpoints/best.pt --labels expert-ads-s$S:bc-e60-hd-rws+dagger2+ppo \
  --episodes 50 --seed 1000 --workers 2 --json $OUT/all8_rws_ppo_s$S.json --markdown $OUT/all8_rws_ppo_s$S.md > $R/eval_ppo_s$S.log 2>&1
date +%s > $R/eval_ppo_s$S.end

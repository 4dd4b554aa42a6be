#!/usr/bin/env bash
# Issue 13: PPO 32 768 frames of recipe=ppo_all_scenarios_teacher (as results/hd_rule_where_safe_students/ppo.sh),
# seed $1, from all8.sh's 60-epoch BC last.pt (no DAgger: two rounds did not help either seed there), frozen
# worktree /work/wt_s6 (9c3f0f1); then the test seeds 1000-1049, 50 per scenario.
S=$1
cd /work/wt_s6 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_s6
R=/work/main/runs/ihs; OUT=/work/main/results/intersection_hold_speed
RUN=$R/all8-s$S-ppo
if [ ! -f $R/ppo_s$S.end ]; then
  date +%s > $R/ppo_s$S.start
  python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=32768 seed=$S num_threads=1 \
    init=$R/all8-s$S/checkpoints/last.pt run_dir=$RUN logger.progress_bar=false > $R/ppo_s$S.log 2>&1
  echo $? > $R/ppo_s$S.rc; date +%s > $R/ppo_s$S.end
fi
if [ ! -f $OUT/all8_hs_ppo_s$S.json ]; then
  date +%s > $R/eval_ppo_s$S.start
  expertad-eval-env --checkpoint $RUN/checkpoints/best.pt --labels expert-ads-s$S:bc-e60-hd-rws-int-hs+ppo \
    --episodes 50 --seed 1000 --workers 2 --json $OUT/all8_hs_ppo_s$S.json --markdown $OUT/all8_hs_ppo_s$S.md > $R/eval_ppo_s$S.log 2>&1
  date +%s > $R/eval_ppo_s$S.end
fi

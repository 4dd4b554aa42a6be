#!/usr/bin/env bash
# Issue 13: PPO 32 768 frames of the recipe on today's definitions (v3), seed $1, from its BC + DAgger best.pt,
# frozen worktree /work/wt_v3 (0c8fd56), then the test evaluation.
S=$1
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/v3
date +%s > $R/ppo_s$S.start
python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=32768 seed=$S num_threads=1 \
  init=$R/expert-ads-s$S/checkpoints/best.pt run_dir=$R/expert-ads-s$S-ppo logger.progress_bar=false > $R/ppo_s$S.log 2>&1
echo $? > $R/ppo_s$S.rc; date +%s > $R/ppo_s$S.end
expertad-eval-env --checkpoint $R/expert-ads-s$S-ppo/checkpoints/best.pt --labels expert-ads-v3-s$S:bc+dagger+ppo \
  --episodes 50 --seed 1000 --workers 1 --json $R/eval_ppo_s$S.json --markdown $R/eval_ppo_s$S.md > $R/eval_ppo_s$S.log 2>&1
date +%s > $R/eval_ppo_s$S.end

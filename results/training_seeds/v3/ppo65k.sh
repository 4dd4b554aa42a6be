#!/usr/bin/env bash
# Seed S (default 1): its PPO continued from its 32 768-frame last.pt to 65 536 frames (a copy of the run folder; resume=true),
# frozen worktree /work/wt_v3, then the test evaluation.
cd /work/wt_v3 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_v3
R=/work/main/runs/v3; S=${1:-1}
date +%s > $R/ppo65k_s$S.start
python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=65536 seed=$S num_threads=1 resume=true \
  init=$R/expert-ads-s$S/checkpoints/best.pt run_dir=$R/expert-ads-s$S-ppo65k logger.progress_bar=false > $R/ppo65k_s$S.log 2>&1
echo $? > $R/ppo65k_s$S.rc; date +%s > $R/ppo65k_s$S.end
expertad-eval-env --checkpoint $R/expert-ads-s$S-ppo65k/checkpoints/best.pt --labels expert-ads-v3-s$S:bc+dagger+ppo65k \
  --episodes 50 --seed 1000 --workers 1 --json $R/eval_ppo65k_s$S.json --markdown $R/eval_ppo65k_s$S.md > $R/eval_ppo65k_s$S.log 2>&1
date +%s > $R/eval_ppo65k_s$S.end

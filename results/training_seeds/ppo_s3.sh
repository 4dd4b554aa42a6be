#!/usr/bin/env bash
# The seed-3 PPO of the eb2 recipe, from the frozen worktree (the teacher of d5e6cdf, as seeds 1 and 2).
cd /work/wt_seeds && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/wt_seeds
R=/work/main/runs/seeds; S=3
date +%s > $R/ppo_s$S.start
python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=32768 seed=$S \
  init=$R/expert-ads-s$S/checkpoints/best.pt run_dir=$R/expert-ads-s$S-ppo > $R/ppo_s$S.log 2>&1
echo $? > $R/ppo_s$S.rc; date +%s > $R/ppo_s$S.end
expertad-eval-env --checkpoint $R/expert-ads-s$S-ppo/checkpoints/best.pt --labels expert-ads-eb2-s$S:bc+dagger+ppo \
  --episodes 50 --seed 1000 --workers 2 --json $R/eval_ppo_s$S.json --markdown $R/eval_ppo_s$S.md > $R/eval_ppo_s$S.log 2>&1
date +%s > $R/eval_ppo_s$S.end

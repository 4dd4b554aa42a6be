#!/usr/bin/env bash
# Issue 13: PPO with the exit lane shaping (env.lane_shaping=0.5) from the eb2 seed-3 BC+DAgger checkpoint, with the
# PPO command of results/training_seeds/ppo_s3.sh otherwise unchanged (its control); frozen worktree of f2dbbbf
# (the lane shaping, highway-dense still on its old set speeds as in the control).
cd /work/wt_lane && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt_lane
R=/work/main/runs/v2; S=3
date +%s > $R/lane_s$S.start
python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher train.total_frames=32768 seed=$S env.lane_shaping=0.5 \
  init=/work/main/runs/seeds/expert-ads-s$S/checkpoints/best.pt run_dir=$R/expert-ads-eb2-s$S-ppo-lane > $R/lane_s$S.log 2>&1
echo $? > $R/lane_s$S.rc; date +%s > $R/lane_s$S.end
expertad-eval-env --checkpoint $R/expert-ads-eb2-s$S-ppo-lane/checkpoints/best.pt --labels expert-ads-eb2-s$S:bc+dagger+ppo-lane0.5 \
  --episodes 50 --seed 1000 --workers 2 --json $R/eval_lane_s$S.json --markdown $R/eval_lane_s$S.md > $R/eval_lane_s$S.log 2>&1
date +%s > $R/eval_lane_s$S.end

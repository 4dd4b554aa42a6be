# @package _global_
# The all-scenario PPO of the shipped policies (checkpoints/README.md): ppo_all_scenarios, run for
# 98 304 frames on one collector worker of 8 envs (slot k drives scenario k, as there), with a goal
# bonus of 5 on the step the goal is first reached (envs/transforms.py GoalBonus: highway-env pays
# nothing for arriving), from a BC checkpoint of recipe=bc_all_scenarios_teacher:
#   python trainers/ppo_finetune.py recipe=ppo_all_scenarios_teacher init=runs/all8t/expert-ads/checkpoints/best.pt \
#       run_dir=runs/all8t/expert-ads-ppo
defaults:
  - ppo_all_scenarios
  - _self_
env:
  goal_bonus: 5.0
collector:
  num_workers: 1
  envs_per_worker: 8
train:
  total_frames: 98304
logger:
  exp_name: ppo_all_scenarios

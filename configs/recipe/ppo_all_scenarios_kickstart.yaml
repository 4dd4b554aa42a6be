# @package _global_
# ppo_all_scenarios_teacher plus the teacher term (kickstarting, trainers/objectives/ppo.py): every state
# the policy visits is labelled by the rule driver (env.teacher=rule: the project's teacher in highway,
# merge, two-way and emergency-brake; the search teacher of the other four costs ~0.5 s a decision,
# too slow to label every PPO frame), and CE(label, pi) is added to the PPO loss at a constant weight:
#   python trainers/ppo_finetune.py recipe=ppo_all_scenarios_kickstart init=RUN_DIR/checkpoints/best.pt \
#       run_dir=runs/all8t/expert-ads-kick
# Measured (results/ppo_teacher_term/): WORSE than plain PPO from the same BC policy, 41 % against 30 %
# collisions on the test seeds (p = 0.001); at loss.teacher_coeff=0.1 loss.teacher_decay_frames=24576 equal
# (30 %). Kept as the measured configuration, not as a recommendation.
defaults:
  - ppo_all_scenarios_teacher
  - _self_
env:
  teacher: rule
loss:
  teacher_coeff: 1.0        # about the size of the clipped objective's gradient at the start
  teacher_decay_frames: 0   # constant: the pull towards the teacher stays while PPO improves the return
train:
  total_frames: 32768
logger:
  exp_name: ppo_all_scenarios_kickstart

# @package _global_
# The all-scenario recipe of issue 13, part 2 of 2: PPO over the eight-scenario mixture.
#   python trainers/ppo_finetune.py recipe=ppo_all_scenarios init=runs/all8/expert-ads/checkpoints/best.pt \
#       run_dir=runs/all8/expert-ads-ppo
# 2 workers x 4 envs = 8 env slots, slot k drives scenario k: every batch holds every scenario.
env:
  scenarios: [highway, highway-dense, merge, roundabout, intersection, exit, two-way, emergency-brake]
collector:
  num_workers: 2
  envs_per_worker: 4
  frames_per_batch: 1024
  asynchronous: false       # on-policy and bit-reproducible
  reset_at_each_iter: true  # a resumed run repeats an uninterrupted one
train:
  total_frames: 32768
  warmup_frames: 4096       # critic only for the first 4 batches (value head on normalised targets)
  actor_ramp_frames: 4096
loss:
  kl_bc_decay_frames: 24576
optim:
  critic_lr: 1.0e-3         # with the PopArt value head: explained variance 0.84 after 8k frames against
                            # 0.64 at 3e-4 and 0.54 without normalisation (docs/ppo.md, value normalisation)
logger:
  exp_name: ppo_all_scenarios
  eval_interval_frames: 8192
  eval_episodes: 4          # per scenario, seeds 100000.. (best.pt by driving score; test seeds are 1000..)
checkpoint:
  interval_frames: 4096

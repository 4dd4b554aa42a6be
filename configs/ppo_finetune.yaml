# PPO fine-tuning of a BC checkpoint (python trainers/ppo_finetune.py init=CKPT run_dir=RUN_DIR train.total_frames=F)
# Groups follow TorchRL's sota-implementations/ppo: env / collector / loss / optim / logger / checkpoint.
# Schema (keys, types, meaning): trainers/config/schema.py (PPOConfig); checks: trainers/config/validate.py.
defaults:
  - ppo_schema
  - model: expert
  - _self_
  - optional recipe: null   # recipe=ppo_all_scenarios: configs/recipe/ (applied over this file)

init: null          # BC (or PPO) checkpoint to start from; null trains from scratch (a baseline)
run_dir: runs/ppo_finetune
seed: 0
resume: true        # continue from RUN_DIR/checkpoints/last.pt when it exists
num_threads: 1      # torch threads of the trainer process (each collector worker uses 1)

# The `model` group (model=expert|dense) is built when training from scratch; with init the
# checkpoint's model config wins.

env:
  scenarios: [highway]      # one name, or a mixture: worker i drives scenarios[i % len(scenarios)]
  collision_penalty: 1.0    # added (as -coefficient) to the reward on the crash step
  goal_bonus: 0.0           # added to the reward on the step the goal is first reached; 0 = none
                            # (highway-env pays nothing for arriving: envs/transforms.py GoalBonus)
  lane_shaping: 0.0         # exit: reward per lane change toward the exit lane, minus as much per change
                            # away from it; 0 = none (envs/transforms.py LaneShaping)
  teacher: rule             # who labels every visited state for loss.teacher_coeff (envs.demonstrator kinds;
                            # "teacher" = the search in 4 scenarios, ~0.5 s a decision on a free core)
  overrides: {}             # highway-env config overrides applied to every training scenario

collector:
  num_workers: 1            # env processes (see `asynchronous`)
  envs_per_worker: 4        # envs stepped one after the other in each worker (torchrl SerialEnv): the
                            # worker's policy forward runs once per step on all of them (batch [n])
  frames_per_batch: 256     # per collected batch (per worker batch when asynchronous)
  asynchronous: true        # true: MultiAsyncCollector, workers keep collecting while the trainer updates
                            #       (policy lag of one batch; weights pushed after each update)
                            # false: in-process Collector (1 worker) / MultiSyncCollector (>1), on-policy
  reset_at_each_iter: false # true (with async false): episodes restart at each batch, envs reseeded from
                            # (seed, iteration), which makes a resumed run repeat an uninterrupted one exactly
  max_frames_per_traj: -1

train:
  total_frames: 40000
  warmup_frames: 2048       # critic warm-up: actor frozen, only critic-only parameters learn
  actor_ramp_frames: 4096   # then the actor LR ramps linearly from 0 to optim.actor_lr (PIRLNav)

loss:
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.003
  critic_coeff: 0.5
  loss_critic_type: l2
  normalize_advantage: true
  switch_coeff: 0.01        # alpha_4 of the switch (load-balancing) loss
  kl_bc_coeff: 0.1          # initial weight of KL(pi_BC || pi); 0 disables the anchor
  kl_bc_decay_frames: 20000 # the weight decays linearly to 0 over this many frames after warm-up
  teacher_coeff: 0.0        # initial weight of CE(env.teacher's action, pi) on the states PPO visits
                            # (kickstarting, Schmitt et al. 2018; DAgger's labels in the RL update); 0 = off
  teacher_decay_frames: 0   # its linear decay to 0 after warm-up; 0 = constant
  recompute_advantage: false  # recompute GAE before every epoch (sota) instead of once per batch (CleanRL)
  value_trunk_grad: null    # value-loss gradients into the shared trunk: null = auto (off with init, so the
                            # critic trains its head only and cannot rewrite the BC features; on from scratch)
  value_norm: true          # PopArt: the value head predicts normalised values, its target statistics move
                            # with each batch (outputs preserved) and the critic loss is in normalised units
  value_norm_beta: 0.05     # step of those statistics per batch (the first batches average exactly)

optim:
  actor_lr: 1.0e-4
  critic_lr: 3.0e-4
  weight_decay: 0.0
  eps: 1.0e-5
  max_grad_norm: 0.5         # per parameter group (actor, critic), each clipped on its own
  num_epochs: 4
  mini_batch_size: 64
  anneal_lr: false          # linear decay of both LRs to 0 over train.total_frames

logger:
  backend: csv              # csv | tensorboard | wandb | none, under RUN_DIR/logs
  exp_name: ppo_finetune
  progress_bar: true
  eval_interval_frames: 8192  # closed-loop evaluation every so many frames (and at the end); 0 disables
  eval_episodes: 10
  eval_seed: 100000         # held-out seeds: eval_seed, eval_seed + 1, ... (training uses `seed`)
  eval_scenarios: null      # null: the training scenarios
  eval_at_start: true       # evaluate the initial policy first (it is the first best.pt candidate)

checkpoint:
  interval_frames: 4096     # last.pt every so many frames (and at the end / on Ctrl-C)

hydra:
  run:
    dir: ${run_dir}
  output_subdir: hydra
  job:
    chdir: false

# Behaviour cloning: python trainers/bc.py data.path=DIR model=expert|dense run_dir=RUN_DIR train.epochs=E
# Schema (keys, types, meaning): trainers/config/schema.py (BCConfig); checks: trainers/config/validate.py.
defaults:
  - bc_schema
  - model: expert
  - _self_
  - optional recipe: null   # recipe=bc_all_scenarios: configs/recipe/ (applied over this file)

seed: 0
# One folder per run; in a multirun (-m) each job gets its own (Hydra's job output dir, or
# RUN_DIR/<job number> when run_dir is given on the command line).
run_dir: ${hydra:runtime.output_dir}
resume: false           # continue RUN_DIR/checkpoints/last.pt
num_threads: 0          # torch threads; 0 = leave as is

data:
  path: null            # TED dataset folder (expertad-collect --out) or a list of them; null -> the default demo set
  val_fraction: 0.15    # share of episodes held out for validation
  verify_checksums: true
  drop_stale_scenarios: false  # a dataset with episodes of a scenario defined otherwise now: refuse it (false)
                               # or leave those episodes out (true); envs.collect.stale_scenarios
  default:              # collected once when data.path is null, then reused
    out: data/default_demo
    scenarios: [highway, merge]
    episodes: 6         # per scenario
    seed: 1000
    workers: 1
    per_group: false    # episodes per skill group (expertad-collect --per-group)

train:
  epochs: 10            # total epochs of the run (a resume continues up to this number)
  batch_size: 64

optim:
  lr: 3.0e-4
  weight_decay: 1.0e-4
  max_grad_norm: 1.0    # 0 = no clipping

loss:
  action_coeff: 1.0     # action cross-entropy
  waypoint_coeff: 0.1   # waypoint L2 [m], masked where the logged future is missing
  switch_coeff: 0.01    # alpha_4 * switch loss (Expert-ADS only)
  value_coeff: 0.0      # critic warm start on discounted returns-to-go; 0 = off
  perception_coeff: 0.1   # alpha_1 * L_perc (BCE of perc_bev on the current occupancy / drivable share)
  prediction_coeff: 0.2   # alpha_2 * L_pred (masked L2 [m] of pred_agents on future_agents)
  gamma: 0.99           # discount of the returns-to-go
  action_weighting: none      # none | balanced: weight the action CE's classes by inverse frequency in the logged data
  action_weighting_power: 1.0 # p of w_c = (N / (C (n_c + 1)))^p (1 = balanced; trainers/objectives/bc.py)

dagger:
  rounds: 0             # DAgger rounds after the BC epochs (0 = plain BC)
  episodes: 4           # learner roll-outs per scenario and round
  epochs: 2             # training epochs on the aggregate after each round
  scenarios: ${data.default.scenarios}
  seed: 50000
  max_steps: 40         # per roll-out
  repeat: 1             # each round's states enter the aggregate this many times (oversampling)
  eval_episodes: 0      # closed-loop check (episodes per scenario) after the BC epochs and after each round,
                        # logged as dagger/eval_* and dagger/closed_loop.jsonl; with it best.pt is the checked
                        # policy with the best driving score (0 = off: best.pt by validation loss)
  eval_seed: 200000     # first seed of those checks (neither the roll-out seeds nor the test seeds 1000..)
  eval_scenarios: null  # null: dagger.scenarios
  eval_workers: 1
  backend: local        # where a round's roll-outs run: local (in this process; a pool of spawned processes
                        # with workers > 1) | ray (Ray tasks, pip install -e '.[ray]'); the same aggregate
  workers: 1            # roll-out processes (local), or CPUs of the local Ray / roll-outs in flight (ray)
  ray_address: ""       # backend ray: an existing cluster (auto, HOST:PORT, ray://HOST:10001); "": start a local Ray

logger:
  backend: csv          # csv | tensorboard | wandb | none
  exp_name: bc
  progress_bar: true

checkpoint:
  interval_epochs: 1    # last.pt every so many epochs (and at the end / on Ctrl-C); best.pt on improvement

hydra:
  run:
    dir: outputs/bc/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/bc/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false

# The shared recipe every cell (variant x training seed) runs: BC (+ DAgger) on one dataset, optional
# PPO, then closed-loop evaluation on the same held-out seeds. Sizes (configs/experiments.yaml) and
# experiments (configs/experiment/*.yaml) override parts of it. The lead sets the final values here.
data:
  # An existing TED dataset (expertad-collect --out), or a list of them; null collects `collect` once
  # (before any cell runs) into `collect.out` and every cell reuses it.
  path: null
  collect:                 # the dataset of configs/recipe/bc_all_scenarios.yaml (issue 13's recipe)
    scenarios: [highway, highway-dense, merge, roundabout, intersection, exit, two-way, emergency-brake]
    episodes: 60         # per skill group (per_group), split over the group's scenarios: 300 episodes
    per_group: true
    seed: 0              # episode i of a scenario uses seed + i (evaluation seeds are far from these)
    workers: 2
    out: data/experiments  # + /<scenarios-episodes-seed hash>, shared by every experiment with that spec
# configs/bc.yaml overrides (nested keys), applied before the variant's own overrides.
bc:                        # as configs/recipe/bc_all_scenarios.yaml
  train: {epochs: 20, batch_size: 64}
  num_threads: 1
  logger: {backend: csv, progress_bar: false}
# DAgger (dagger.* of configs/bc.yaml); scenarios null = the dataset's scenarios.
dagger:                    # as configs/recipe/bc_all_scenarios.yaml, without the closed-loop checks
  rounds: 4
  episodes: 6
  epochs: 3
  max_steps: 40
  seed: 50000
  scenarios: null
# PPO fine-tuning of the BC checkpoint (configs/ppo_finetune.yaml); total_frames 0 = no PPO.
ppo:
  total_frames: 0
  scenarios: null        # null = the dataset's scenarios
  overrides:             # any keys of configs/ppo_finetune.yaml (nested)
    collector: {asynchronous: false, num_workers: 1}
    logger: {backend: csv, progress_bar: false, eval_interval_frames: 0}
    num_threads: 1
  checkpoint: last       # the PPO checkpoint that is evaluated: last | best
# Closed-loop evaluation, deterministic actions; every cell runs every split on the same seeds.
eval:
  splits:
    heldout:
      scenarios: [highway, highway-dense, merge, roundabout, intersection, exit, two-way, emergency-brake]
      episodes: 30       # per scenario (episode i uses seed + i)
      seed: 100000
      overrides: {}      # highway-env config overrides (unseen configurations)
# Latency / GFLOPs of each variant's trained model: batch 1, one thread, variants interleaved.
latency:
  calls: 200
  warmup: 10

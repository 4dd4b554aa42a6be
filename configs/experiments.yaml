# The paper's experiments: python trainers/experiments.py experiment=NAME size=smoke|reduced|full
# One config per experiment in configs/experiment/ (variants, seeds, claims); the shared training and
# evaluation recipe in configs/experiment/recipe/; `sizes` scale the recipe (docs/experiments.md).
# Checks: trainers/experiments/spec.py (one-line errors, exit 2).
defaults:
  - experiments_schema
  - experiment/recipe@recipe: all_scenarios
  - _self_
  - experiment: table1
  - override hydra/job_logging: stdout   # no log file in results/NAME/

size: full               # smoke | reduced | full (the keys of `sizes`)
workers: 2               # cells run in parallel over this many spawned processes (1 = inline), 1 torch thread each
out_dir: results/${experiment.name}   # results/NAME/: cells.jsonl, episodes.jsonl, table.md, claims.json, *.png
work_dir: runs/experiments/${experiment.name}  # each cell's BC / PPO run folder (checkpoints, logs)
dry_run: false           # print the plan and the time estimate, run nothing
progress_bar: true       # tqdm bar of cells done / time left (plain lines when not a terminal)
alpha: 0.05              # significance level of the claims' tests

# Each size merges onto the recipe (`recipe`) and may set `seeds` (training seeds) and `variants` (a
# subset of the experiment's variants, in order; null = all). An experiment may override its sizes.
sizes:
  smoke:                 # end to end in < 3 minutes on 2 cores (tests/test_experiments.py)
    seeds: [0]
    variants: null
    recipe:
      data:
        path: null
        collect: {scenarios: [highway, merge], episodes: 2, seed: 0, workers: 1}
      bc: {train: {epochs: 1}}
      dagger: {rounds: 0}
      ppo: {total_frames: 0}
      eval:
        splits:
          heldout: {scenarios: [merge], episodes: 2, seed: 100000, overrides: {}}
      latency: {calls: 20, warmup: 3}
  reduced:               # the smallest runs that still say something (stated next to every result)
    seeds: [0, 1, 2]
    variants: null
    recipe:
      bc: {train: {epochs: 6}}
      dagger: {rounds: 2, episodes: 4, epochs: 1}
      eval:
        splits:
          heldout: {episodes: 10}
  full:                  # the issue's sizes: >= 3 training seeds, >= 30 evaluation episodes per scenario
    seeds: [0, 1, 2]
    variants: null
    recipe: {}

hydra:
  run:
    dir: ${out_dir}
  output_subdir: null
  job:
    chdir: false

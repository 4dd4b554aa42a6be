"""Closed- and open-loop evaluation of policies (library of `expertad-eval-env`, used by the trainers).

Modules, from the bottom up:

- `stats`: Wilson, Student-t and sign-test statistics (scipy.stats).
- `metrics`: `EpisodeRecord` and the metric definitions (success, route completion, driving score, ...).
- `open_loop`: open-loop metrics on logged trajectories (L2, planned collision, action accuracy).
- `rollout`: `PolicySpec`, `EpisodeTask`, one closed-loop episode (`run_episode`).
- `runner`: checkpoint validation, the episode pool, `evaluate_policies`, `evaluate_dataset`.
- `report`: markdown tables and the JSON file; `plots`: PNG charts; `video`: the GIF of one episode.

Nothing is imported here: a module loads only what it needs (`stats`, `metrics` and `report` run no
env and load no policy, so they work on saved results).
"""

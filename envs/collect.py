"""`expertad-collect`: log demonstrator episodes as a dataset (docs/dataset.md).

expertad-collect --scenario highway,merge --episodes 100 --seed 0 --out data/demo [--workers 2]
                 [--demonstrator rule|lookahead] [--force]

Episode i of scenario j uses env seed `seed + i` (the same seeds for every scenario); the episodes
of all scenarios are split into contiguous seed ranges, one per worker process (spawned, one
torch thread each). Everything is written to a temporary folder and renamed at the end.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
from typing import Any

import torch
from tensordict import TensorDictBase
from tqdm import tqdm

from envs.dataset import DatasetError, prepare_out, write_dataset
from envs.scenarios import SCENARIOS, get_scenario

_ENVS: dict[tuple[str, str], Any] = {}


def collect_episode(scenario: str, seed: int, demonstrator: str = "rule") -> TensorDictBase:
    """One demonstrator episode of `scenario` with env seed `seed`, TED layout [T]."""
    from envs.demonstrator_policy import DemonstratorPolicy
    from envs.make import make_env

    key = (scenario, demonstrator)
    if key not in _ENVS:
        _ENVS[key] = make_env(scenario, seed=seed, expert_labels=True, demonstrator=demonstrator)
    env = _ENVS[key]
    env.set_seed(seed)
    sc = get_scenario(scenario)
    max_steps = int(sc.config["duration"] * sc.config["policy_frequency"]) + 1
    with torch.no_grad():
        td = env.rollout(max_steps, DemonstratorPolicy(), break_when_any_done=True)
    return td.to_tensordict()


def _worker_init() -> None:
    torch.set_num_threads(1)


def _job(args: tuple[str, int, str]) -> tuple[str, int, TensorDictBase]:
    scenario, seed, demonstrator = args
    return scenario, seed, collect_episode(scenario, seed, demonstrator)


def run_jobs(jobs: list[tuple[str, int, str]], workers: int, *, progress: bool = True, pool: Any = None) -> list:
    """Run (scenario, seed, demonstrator) episode jobs in order; contiguous seed ranges, one per
    worker (a spawned Pool, created here unless `pool` is given). Returns (scenario, seed, td)."""
    results: list[tuple[str, int, TensorDictBase]] = []
    bar = tqdm(total=len(jobs), desc="collect", unit="ep", disable=not progress)
    try:
        if workers == 1 and pool is None:
            for job in jobs:
                results.append(_job(job))
                bar.update()
        else:
            chunk = -(-len(jobs) // workers)
            own = pool is None
            pool = pool or mp.get_context("spawn").Pool(workers, initializer=_worker_init)
            try:
                for res in pool.imap(_job, jobs, chunksize=chunk):
                    results.append(res)
                    bar.update()
            finally:
                if own:
                    pool.close()
                    pool.join()
    finally:
        bar.close()
    return results


def collect(
    scenarios: list[str], episodes: int, seed: int, out: str, *, workers: int = 1, demonstrator: str = "rule",
    force: bool = False, progress: bool = True,
) -> dict[str, Any]:
    """Collect `episodes` per scenario and write the dataset at `out`; returns the manifest."""
    for name in scenarios:
        get_scenario(name)
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    prepare_out(out, force)  # fail before spending minutes collecting
    jobs = [(name, seed + i, demonstrator) for name in scenarios for i in range(episodes)]
    results = run_jobs(jobs, workers, progress=progress)
    eps = [td for _, _, td in results]
    stats_by = {name: [i for i, (n, _, _) in enumerate(results) if n == name] for name in scenarios}
    manifest = {
        "scenarios": {name: {"env_id": get_scenario(name).env_id, "config": get_scenario(name).full_config()}
                      for name in scenarios},
        "seeds": {name: [s for n, s, _ in results if n == name] for name in scenarios},
        "episode_index": [{"episode": i, "scenario": n, "seed": s} for i, (n, s, _) in enumerate(results)],
        "demonstrator": demonstrator,
        "future_targets": "future_ego/future_agents at t+1,t+2,t+3 s in the ego frame at t; past the episode "
                          "end the last position is held and future_ego_mask is False",
    }
    return write_dataset(out, eps, manifest, force=force, stats_by=stats_by)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="expertad-collect", description="Log demonstrator episodes as a dataset.")
    ap.add_argument("--scenario", required=True, help=f"comma-separated, from: {','.join(SCENARIOS)}")
    ap.add_argument("--episodes", type=int, required=True, help="episodes per scenario")
    ap.add_argument("--seed", type=int, default=0, help="first env seed; episode i uses seed+i")
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--demonstrator", choices=("rule", "lookahead"), default="rule")
    ap.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    args = ap.parse_args(argv)
    try:
        m = collect(args.scenario.split(","), args.episodes, args.seed, args.out, workers=args.workers,
                    demonstrator=args.demonstrator, force=args.force)
    except (DatasetError, ValueError) as e:
        print(f"expertad-collect: {e}", file=sys.stderr)
        return 2
    s = m["stats"]["overall"]
    print(f"wrote {args.out}: {m['episodes']} episodes, {m['transitions']} transitions, "
          f"collision rate {s['collision_rate']:.1%}, mean return {s['mean_return']:.2f}, mean speed {s['mean_speed']:.1f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

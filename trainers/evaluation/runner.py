"""Evaluate several policies on the same seeds: checkpoint validation, the episode pool, aggregation.

    results = evaluate_policies([PolicySpec("bc", "checkpoint", "runs/bc/checkpoints/best.pt")],
                                ["highway", "merge"], episodes=20, seed=1000, overrides={})

Every policy sees the same seeds: episode i of every scenario is reset with seed S+i, so the
per-seed paired comparison (`metrics.paired_comparison`) compares like with like. Episodes run
inline, in a pool of spawned processes or (`backend="ray"`) as Ray tasks (envs/parallel.py), with
the same results (latencies aside). `evaluate_dataset` gives the
open-loop metrics of checkpoints on a logged dataset.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from multiprocessing import get_context
from typing import Any

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from envs.dataset import DatasetError, load_dataset
from envs.observation import ObservationConfig
from envs.parallel import map_tasks
from envs.scenarios import get_scenario, scenario_definition
from expertad.errors import InputError
from policies.checkpoint import CheckpointError, load_checkpoint
from trainers.common.pools import stop_pool
from trainers.evaluation.metrics import EpisodeRecord, aggregate_policy, paired_comparison
from trainers.evaluation.open_loop import OpenLoopMetrics
from trainers.evaluation.rollout import (
    EpisodeTask,
    PolicySpec,
    checkpoint_obs_config,
    load_checkpoint_policy,
    make_eval_env,
    run_episode,
)

__all__ = [
    "EvalInputError",
    "PolicySpec",
    "one_line",
    "validate_checkpoints",
    "run_all",
    "evaluate_policies",
    "evaluate_dataset",
]

# Targets `evaluate_dataset` scores the policy against (written by envs.collect / envs.dataset).
OPEN_LOOP_FIELDS = ("action", "future_ego", "future_ego_mask", "future_agents", "future_agents_mask")


class EvalInputError(InputError):
    """A user input problem of the evaluation; its message is printed as one line."""


def one_line(text: str) -> str:
    return " ".join(text.split()) or "no message"


def validate_checkpoints(paths: Sequence[str], scenario: str, seed: int, overrides: dict[str, Any]) -> list[str]:
    """Every checkpoint is checked (file, format, model build, obs spec against the env, weights).

    Returns one message per bad checkpoint, so a bad one never hides the problems of the next.
    """
    errors: list[str] = []
    envs: dict[ObservationConfig, Any] = {}  # one env per observation the checkpoints read
    try:
        for path in paths:
            try:
                load_checkpoint(path)  # file-level problems first: no env needed to find them
                obs_config = checkpoint_obs_config(path)
                if obs_config not in envs:
                    envs[obs_config] = make_eval_env(scenario, seed, overrides, obs_config=obs_config)
                load_checkpoint_policy(path, envs[obs_config])  # model_cfg, obs spec against the env, weights
            except CheckpointError as err:
                errors.append(one_line(str(err)))
    finally:
        for env in envs.values():
            env.close()
    return errors


def _init_worker(threads: int = 1) -> None:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    torch.set_num_threads(threads)


def _run_task(task: EpisodeTask) -> dict[str, Any]:
    return run_episode(task).to_dict()


def run_all(tasks: Sequence[EpisodeTask], workers: int, progress: bool = True, threads: int = 1,
            backend: str = "local", ray_address: str = "") -> list[EpisodeRecord]:
    """Run the episodes inline (workers=1) or in a pool of spawned processes; results in task order.

    `backend="ray"`: as Ray tasks (a local Ray of `workers` CPUs, or the cluster at `ray_address`;
    checkpoints are read by the workers from their paths, so a cluster needs them on every node)."""
    bar = tqdm(total=len(tasks), desc="episodes", unit="ep", disable=None if progress else True, file=sys.stderr)
    results: dict[int, EpisodeRecord] = {}
    try:
        if backend == "ray":
            def arrived(i: int, record: dict[str, Any]) -> None:
                results[i] = EpisodeRecord.from_dict(record)
                bar.update(1)

            map_tasks(_run_task, list(tasks), backend="ray", workers=workers, ray_address=ray_address,
                      setup=partial(_init_worker, threads), on_result=arrived)
        elif workers <= 1:
            for i, task in enumerate(tasks):
                results[i] = run_episode(task)
                bar.update(1)
        else:
            ctx = get_context("spawn")
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                       initargs=(threads,))
            try:
                futures = {pool.submit(_run_task, task): i for i, task in enumerate(tasks)}
                for future in as_completed(futures):
                    results[futures[future]] = EpisodeRecord.from_dict(future.result())
                    bar.update(1)
            except BaseException:  # an error, Ctrl-C or SIGTERM: do not wait for the queued episodes
                stop_pool(pool)
                raise
            pool.shutdown()
    finally:
        bar.close()
    return [results[i] for i in range(len(tasks))]


def evaluate_policies(
    policies: Sequence[PolicySpec],
    scenarios: Sequence[str],
    episodes: int,
    seed: int,
    overrides: dict[str, Any],
    deterministic: bool = True,
    workers: int = 1,
    progress: bool = True,
    threads: int = 1,
    backend: str = "local",
    ray_address: str = "",
) -> dict[str, Any]:
    """Run every policy on every scenario with seeds seed..seed+episodes-1; the results dict (JSON-ready).

    `backend`, `ray_address`: where the episodes run (`run_all`)."""
    frozen = tuple(sorted(overrides.items()))
    tasks = [
        EpisodeTask(policy, scenario, seed + i, frozen, deterministic)
        for policy in policies
        for scenario in scenarios
        for i in range(episodes)
    ]
    records = run_all(tasks, workers, progress, threads, backend, ray_address)
    skill_of = {name: get_scenario(name).skill for name in scenarios}
    out: dict[str, Any] = {
        "config": {
            "scenarios": list(scenarios),
            "episodes": episodes,
            "seeds": [seed + i for i in range(episodes)],
            "overrides": dict(overrides),
            "deterministic": deterministic,
            # what each scenario was when evaluated (compare refuses to pair across definitions)
            "scenario_definitions": {name: scenario_definition(name) for name in scenarios},
            "workers": workers,
            **({"backend": backend} if backend != "local" else {}),
            "metric_notes": "95% CIs: Wilson for rates, Student-t for means; groups pool episodes; "
            "DS = RC * 0.60^collisions * 0.65^offroad per episode; TTC threshold 1.5 s",
        },
        "policies": {},
        "comparisons": [],
    }
    by_policy: dict[str, list[EpisodeRecord]] = {}
    for task, record in zip(tasks, records):
        by_policy.setdefault(task.policy.label, []).append(record)
    for policy in policies:
        recs = by_policy[policy.label]
        result = aggregate_policy(recs, skill_of)
        result["policy"] = {"kind": policy.kind, "path": policy.path, "demonstrator": policy.demonstrator}
        result["episode_records"] = [r.to_dict() for r in recs]
        out["policies"][policy.label] = result
    base = policies[0]
    for other in policies[1:]:
        a, b = by_policy[base.label], by_policy[other.label]
        comparison = {"a": base.label, "b": other.label, "overall": paired_comparison(a, b), "scenarios": {}}
        for name in scenarios:
            comparison["scenarios"][name] = paired_comparison(
                [r for r in a if r.scenario == name], [r for r in b if r.scenario == name]
            )
        out["comparisons"].append(comparison)
    return out


def evaluate_dataset(policies: Sequence[PolicySpec], directory: str, split: str = "all",
                     batch_size: int = 64, deterministic: bool = True) -> dict[str, Any]:
    """Open-loop metrics (`open_loop.OpenLoopMetrics`) of every checkpoint on a logged dataset.

    split "all" scores every transition (a held-out dataset); "val" only the validation episodes of
    `load_dataset`'s default split (the one BC validates on). The checkpoints are validated (and
    cached) beforehand by `validate_checkpoints`.
    """
    try:
        loaded = load_dataset(directory, val_fraction=0.0 if split == "all" else 0.1)
    except DatasetError as err:
        raise EvalInputError(f"--dataset: {err}") from None
    data = loaded.train if split == "all" else loaded.val
    keys = set(data.keys(True, True))
    missing = [k for k in OPEN_LOOP_FIELDS if k not in keys]
    if missing:
        raise EvalInputError(f"--dataset {directory}: lacks the BC target field(s) {', '.join(missing)}")
    out: dict[str, Any] = {"dataset": str(directory), "split": split, "transitions": int(data.batch_size[0]),
                           "policies": {}}
    exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    for policy in policies:
        actor, _meta = load_checkpoint_policy(policy.path, None)
        metrics = OpenLoopMetrics()
        with torch.no_grad(), set_exploration_type(exploration):
            for start in range(0, data.batch_size[0], batch_size):
                batch = data[start : start + batch_size].to_tensordict()
                target_action = batch["action"].clone()
                result = actor(batch.exclude("action"))
                metrics.update(
                    result,
                    target_action,
                    future_ego=batch["future_ego"],
                    future_ego_valid=batch["future_ego_mask"],
                    agents_xy=batch["future_agents"],
                    agents_valid=batch["future_agents_mask"],
                )
        out["policies"][policy.label] = metrics.compute()
    return out

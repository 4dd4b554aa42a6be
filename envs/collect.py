"""`expertad-collect`: log demonstrator episodes as a dataset (docs/dataset.md).

expertad-collect --scenario highway,merge --episodes 100 --seed 0 --out data/demo [--workers 2]
                 [--demonstrator teacher|rule|search|lookahead] [--force] [--per-group] [--backend local|ray] [--ray-address ADDR]

With `--per-group`, `--episodes` counts per skill group (envs.scenarios: overtake, merge, give_way,
navigation, emergency_brake), split evenly over the group's scenarios in the list (the first ones
get the remainder), so every group weighs the same in the dataset whatever its number of scenarios.

Episode i of scenario j uses env seed `seed + i` (the same seeds for every scenario). With several
workers (spawned processes, one torch thread each) the episodes are handed out one at a time,
interleaved across scenarios, to whichever worker is free, so every worker stays busy and the
progress bar moves with each finished episode; the results are put back in (scenario, seed) order,
so the dataset does not depend on the number of workers. Workers send episodes back as plain
numpy arrays (pickled through the pool's pipe), never as torch tensors: torch shares tensors between
processes through file descriptors, and a long collection would run out of them. Everything is
written to a temporary folder and renamed at the end. `--backend ray` hands the same jobs, in the
same order, to Ray tasks instead (envs/parallel.py: a local Ray of `--workers` CPUs, or the cluster
at `--ray-address`; docs/scale-out.md), with the same dataset.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import threading
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tqdm import tqdm

from envs.dataset import prepare_out, write_dataset
from envs.demonstrator import DEMONSTRATOR_KINDS, driver_kind
from envs.demonstrator.params import (PARAMS_BEFORE_RECORDING, SEARCH_PARAMS_BEFORE_RECORDING, driver_params,
                                      search_params)
from envs.demonstrator_policy import DemonstratorPolicy
from envs.exits import run_interruptible
from envs.make import make_env
from envs.observation import ObservationConfig
from envs.parallel import BACKENDS, add_backend_arguments, import_ray, map_tasks
from envs.scenarios import SCENARIOS, get_scenario, scenario_definition
from expertad.errors import EXIT_BAD_INPUT, InputError

_ENVS: dict[tuple[str, str, bool], Any] = {}


def collect_episode(scenario: str, seed: int, demonstrator: str = "teacher", agent_intent: bool = False) -> TensorDictBase:
    """One demonstrator episode of `scenario` with env seed `seed`, TED layout [T]; `agent_intent`: the
    agents' turn intent in the observation (`ObservationConfig.agent_intent`)."""
    key = (scenario, demonstrator, bool(agent_intent))
    if key not in _ENVS:
        _ENVS[key] = make_env(scenario, seed=seed, expert_labels=True, demonstrator=demonstrator,
                              obs_config=ObservationConfig(agent_intent=bool(agent_intent)))
    env = _ENVS[key]
    env.set_seed(seed)
    sc = get_scenario(scenario)
    max_steps = int(sc.config["duration"] * sc.config["policy_frequency"]) + 1
    with torch.no_grad():
        td = env.rollout(max_steps, DemonstratorPolicy(), break_when_any_done=True)
    return td.to_tensordict()


def init_worker() -> None:
    """Initializer of a collection worker process: one torch thread (the workers are the parallelism)."""
    torch.set_num_threads(1)


# An episode as it crosses a process boundary: (batch size, [(key, array), ...]), plain numpy only.
PackedEpisode = tuple[tuple[int, ...], list[tuple[tuple[str, ...], np.ndarray]]]


def pack_episode(td: TensorDictBase) -> PackedEpisode:
    """`td` as numpy copies of its leaves (nothing that torch would share through a file descriptor)."""
    leaves = []
    for key, value in td.items(include_nested=True, leaves_only=True):
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"episode field {key!r} is a {type(value).__name__}, not a tensor")
        leaves.append((key if isinstance(key, tuple) else (key,), value.detach().cpu().numpy().copy()))
    return tuple(td.batch_size), leaves


def unpack_episode(packed: PackedEpisode) -> TensorDict:
    batch_size, leaves = packed
    td = TensorDict({}, batch_size=list(batch_size))
    for key, array in leaves:
        td.set(key, torch.from_numpy(array))
    return td


def _job(args: tuple) -> tuple[int, str, int, PackedEpisode]:
    # (index, scenario, seed, demonstrator[, agent_intent])
    index, scenario, seed, demonstrator, *intent = args
    return index, scenario, seed, pack_episode(collect_episode(scenario, seed, demonstrator, *intent))


def dispatch_order(jobs: list[tuple[str, int, str]]) -> list[int]:
    """Job indices in the order they are handed to the workers: round-robin over the scenarios
    (k-th episode of every scenario, then the (k+1)-th, ...), so no worker is left with one slow
    scenario at the end."""
    by_scenario: dict[str, list[int]] = {}
    for i, job in enumerate(jobs):
        by_scenario.setdefault(job[0], []).append(i)
    order = []
    for k in range(max((len(v) for v in by_scenario.values()), default=0)):
        order.extend(v[k] for v in by_scenario.values() if k < len(v))
    return order


def abandon_pool(pool: Any, wait_s: float = 5.0) -> None:
    """Stop a multiprocessing Pool without waiting on it. `Pool.terminate()` (and `join()`) join
    its result-handler thread, which blocks forever when a worker died in the middle of sending an
    episode (a partial message left on the result pipe): Ctrl-C to the process group did that,
    and expertad-collect hung. The workers are killed first, then terminate runs in a daemon
    thread that gets `wait_s` seconds."""
    for proc in list(getattr(pool, "_pool", None) or ()):  # Pool's worker processes (no public accessor)
        proc.kill()
    stopper = threading.Thread(target=pool.terminate, name="pool-terminate", daemon=True)
    stopper.start()
    stopper.join(timeout=wait_s)


def _run_on_ray(tasks: list, workers: int, ray_address: str, done: dict, bar: Any) -> None:
    """The jobs as Ray tasks (envs.parallel.map_tasks: a local Ray of `workers` CPUs, or the cluster
    at `ray_address`), handed out in `tasks` order, at most `workers` at a time."""
    def arrived(_k: int, result: tuple) -> None:
        index, scenario, seed, (batch_size, leaves) = result
        # Ray hands numpy arrays back read-only, in its object store: copied out before torch takes them
        done[index] = (scenario, seed, unpack_episode((batch_size, [(k, a.copy()) for k, a in leaves])))
        bar.update()

    map_tasks(_job, tasks, backend="ray", workers=workers, ray_address=ray_address, setup=init_worker,
              on_result=arrived)


def run_jobs(jobs: list[tuple], workers: int, *, progress: bool = True, pool: Any = None,
             backend: str = "local", ray_address: str = "") -> list:
    """Run (scenario, seed, demonstrator[, agent_intent]) episode jobs; returns [(scenario, seed, td)] in the order of
    `jobs`, whatever the number of workers. With workers > 1 (a spawned Pool, created here unless
    `pool` is given) the jobs go out one at a time, interleaved over the scenarios (`dispatch_order`),
    to whichever worker is free. `backend="ray"`: the same jobs, in the same order, on Ray
    (`_run_on_ray`), with the same episodes."""
    done: dict[int, tuple[str, int, TensorDictBase]] = {}
    bar = tqdm(total=len(jobs), desc="collect", unit="ep",
               disable=None if progress else True)  # None: no bar unless stderr is a terminal (log files)
    tasks = [(i, *jobs[i]) for i in dispatch_order(jobs)]
    try:
        if backend == "ray":
            _run_on_ray(tasks, workers, ray_address, done, bar)
            results = iter(())
            own = False
        elif workers == 1 and pool is None:
            results = map(_job, tasks)
            own = False
        else:
            own = pool is None
            pool = pool or mp.get_context("spawn").Pool(workers, initializer=init_worker)
            results = pool.imap_unordered(_job, tasks, chunksize=1)
        try:
            for index, scenario, seed, packed in results:
                done[index] = (scenario, seed, unpack_episode(packed))
                bar.update()
        except BaseException:
            if own:  # an error or Ctrl-C: do not wait for the episodes still queued
                abandon_pool(pool)
                own = False  # nothing left to close or join
            raise
        finally:
            if own:
                pool.close()
                pool.join()
    finally:
        bar.close()
    if sorted(done) != list(range(len(jobs))):
        raise RuntimeError(f"collection returned {len(done)} of {len(jobs)} episodes")
    return [done[i] for i in range(len(jobs))]


def episodes_per_scenario(scenarios: list[str], episodes: int, per_group: bool = False) -> dict[str, int]:
    """Episodes of each scenario: `episodes` each, or with `per_group` `episodes` per skill group
    split evenly over that group's scenarios (remainder to the first ones in the list)."""
    if not per_group:
        return {name: episodes for name in scenarios}
    groups: dict[str, list[str]] = {}
    for name in scenarios:
        groups.setdefault(get_scenario(name).skill, []).append(name)
    counts = {}
    for members in groups.values():
        base, extra = divmod(episodes, len(members))
        for i, name in enumerate(members):
            counts[name] = base + (1 if i < extra else 0)
    short = [name for name in scenarios if counts[name] < 1]
    if short:
        raise InputError(f"--episodes {episodes} per skill group leaves no episode for {', '.join(short)}: "
                         f"expected at least the group's number of scenarios")
    return {name: counts[name] for name in scenarios}


def stale_scenarios(manifest: dict[str, Any]) -> list[str]:
    """Scenarios of a dataset whose episodes were collected under another definition (env id or
    config) than the registry's now, e.g. emergency-brake before its set speeds were fixed, or
    labelled by a driver with other parameters: the rule driver's (`driver_params`; a parameter the
    manifest does not record, all of them before 2026-12-20, is read as `PARAMS_BEFORE_RECORDING` gives
    it; a scenario missing from a manifest that records parameters is stale) and, where
    the search labelled a scenario, the search's (`search_params`; unrecorded: SEARCH_PARAMS_BEFORE_RECORDING)."""
    recorded = manifest.get("driver_params")
    kinds = manifest.get("demonstrator_per_scenario") or {}
    stale = []
    for name, entry in (manifest.get("scenarios") or {}).items():
        if name not in SCENARIOS or entry != scenario_definition(name):  # both JSON types
            stale.append(name)
            continue
        now = json.loads(json.dumps(driver_params(name)))
        if recorded is not None and name not in recorded:
            stale.append(name)
            continue
        # a parameter the manifest does not record (all of them, before 2026-12-20) drove as
        # PARAMS_BEFORE_RECORDING says
        then = {**now, **PARAMS_BEFORE_RECORDING, **(recorded[name] if recorded is not None else {})}
        if then != now:
            stale.append(name)
            continue
        kind = kinds.get(name) or driver_kind(name, str(manifest.get("demonstrator", "rule")))
        if kind == "search":
            then = (manifest.get("search_params") or {}).get(name, SEARCH_PARAMS_BEFORE_RECORDING)
            if then != json.loads(json.dumps(search_params(name))):
                stale.append(name)
    return sorted(stale)


def collect(
    scenarios: list[str], episodes: int, seed: int, out: str, *, workers: int = 1, demonstrator: str = "teacher",
    force: bool = False, progress: bool = True, per_group: bool = False, backend: str = "local",
    ray_address: str = "", agent_intent: bool = False,
) -> dict[str, Any]:
    """Collect `episodes` per scenario (per skill group with `per_group`) and write the dataset at
    `out`; returns the manifest. `backend="ray"` runs the episodes on Ray (`workers` CPUs of a local
    Ray, or the cluster at `ray_address`); the dataset is the same. `agent_intent`: observations with
    the agents' turn intent (agents [K, T, 10]; BC reads the observation's sizes from the data)."""
    for name in scenarios:
        get_scenario(name)
    if len(set(scenarios)) != len(scenarios):
        raise InputError(f"--scenario lists a scenario twice: {','.join(scenarios)}")
    if episodes < 1:
        raise InputError(f"--episodes must be >= 1, got {episodes}")
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        raise InputError(f"--backend {backend!r}: expected {' | '.join(BACKENDS)}")
    if demonstrator not in DEMONSTRATOR_KINDS:
        raise InputError(f"--demonstrator {demonstrator!r}: expected one of {', '.join(DEMONSTRATOR_KINDS)}")
    if backend == "ray":
        import_ray()  # not installed: one line, before anything is collected
    counts = episodes_per_scenario(scenarios, episodes, per_group)
    prepare_out(out, force)  # fail before spending minutes collecting
    jobs = [(name, seed + i, demonstrator, agent_intent) for name in scenarios for i in range(counts[name])]
    kinds = {name: driver_kind(name, demonstrator) for name in scenarios}
    results = run_jobs(jobs, workers, progress=progress, backend=backend, ray_address=ray_address)
    eps = [td for _, _, td in results]
    stats_by = {name: [i for i, (n, _, _) in enumerate(results) if n == name] for name in scenarios}
    manifest = {
        "scenarios": {name: scenario_definition(name) for name in scenarios},
        "seeds": {name: [s for n, s, _ in results if n == name] for name in scenarios},
        "episode_index": [{"episode": i, "scenario": n, "seed": s} for i, (n, s, _) in enumerate(results)],
        "demonstrator": demonstrator,
        "agent_intent": bool(agent_intent),
        "demonstrator_per_scenario": kinds,
        "driver_params": {name: driver_params(name) for name in scenarios},
        "search_params": {name: search_params(name) for name in scenarios if kinds[name] == "search"},
        "recipe": {"episodes": episodes, "per_group": per_group, "episodes_per_scenario": counts,
                   "first_seed": seed},
        "future_targets": "future_ego/future_agents at t+1,t+2,t+3 s in the ego frame at t; past the episode "
                          "end the last position is held and future_ego_mask is False",
    }
    return write_dataset(out, eps, manifest, force=force, stats_by=stats_by)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="expertad-collect", description="Log demonstrator episodes as a dataset.")
    ap.add_argument("--scenario", required=True, help=f"comma-separated, from: {','.join(SCENARIOS)}")
    ap.add_argument("--episodes", type=int, required=True, help="episodes per scenario (per skill group with --per-group)")
    ap.add_argument("--seed", type=int, default=0, help="first env seed; episode i uses seed+i")
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=1,
                    help="spawned processes (local), or CPUs of the local Ray / episodes in flight (ray)")
    add_backend_arguments(ap, same="same dataset")
    ap.add_argument("--demonstrator", choices=DEMONSTRATOR_KINDS, default="teacher",
                    help="who drives (envs.demonstrator): teacher = each scenario's teacher (rule or search)")
    ap.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    ap.add_argument("--per-group", action="store_true",
                    help="--episodes per skill group, split over the group's scenarios (a dataset balanced by skill)")
    ap.add_argument("--agent-intent", action="store_true",
                    help="observations with the other vehicles' turn intent (agents [K, T, 10]; not the default)")
    args = ap.parse_args(argv)
    def body() -> int:
        try:
            m = collect(args.scenario.split(","), args.episodes, args.seed, args.out, workers=args.workers,
                        demonstrator=args.demonstrator, force=args.force, per_group=args.per_group,
                        backend=args.backend, ray_address=args.ray_address, agent_intent=args.agent_intent)
        except InputError as e:
            print(f"expertad-collect: {e}", file=sys.stderr)
            return EXIT_BAD_INPUT
        s = m["stats"]["overall"]
        print(f"wrote {args.out}: {m['episodes']} episodes, {m['transitions']} transitions, "
              f"collision rate {s['collision_rate']:.1%}, mean return {s['mean_return']:.2f}, mean speed {s['mean_speed']:.1f} m/s")
        return 0

    # Ctrl-C / SIGTERM: run_jobs terminates the pool, nothing is written; exit 130 / 143
    return run_interruptible(body, "expertad-collect")



if __name__ == "__main__":
    sys.exit(main())

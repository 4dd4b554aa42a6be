"""`expertad-bench throughput`: PPO training frames/s against the simulator's own rate, side by side.

Rows, measured in one run, interleaved (raw, torchrl, ppo x1, ppo x2, collector, sb3, raw, ...), medians
over `--repeats`:

- raw gym env.step: highway-env's gymnasium env of the scenario (make_raw_env), random available
  actions, no observation building, no policy: the simulator's rate;
- torchrl env.step: `envs.make_env` of the same scenario (structured observation, transforms),
  random actions, no policy;
- collector alone: one PPO row's worker without the trainer: the trainer's own collector
  (`make_collector`, in-process, sync) over the same envs (SerialEnv of `--envs-per-worker`) with
  the model the PPO rows train, no update: what a worker really costs per frame (env steps, the
  batched policy forward, torchrl's collector bookkeeping);
- PPO, 1 worker / 2 workers: the real trainer (`trainers.rl.loop.train_ppo`) with
  MultiAsyncCollector (collection overlaps the update), steady-state frames/s (`time/fps_steady`:
  from the end of the first batch's update; process start-up, the first batch and its update
  excluded);
- SB3 PPO (if stable-baselines3 is installed): MlpPolicy on the raw gym env with highway-env's
  Kinematics observation (SB3 cannot read our nested structured observation), same frames per
  batch / minibatch / epochs, one process.

Targets (issue 15): PPO x2 >= 1.5 x SB3, PPO x1 >= 0.9 x the bound below. Ratios are printed; the
machine's cores are shared, so read the ratios rather than absolute figures.

Per-frame costs and the bounds they imply are printed too: a worker spends what the collector-alone
row measures per frame (for reference, also split as torchrl env step + its share of one batched
policy forward), the trainer spends (update time / frames per batch); with async collection they
overlap on different cores, so W workers run at most at min(W / worker cost, 1 / trainer cost,
min(cores, W + 1) / (worker cost + trainer cost)) frames/s (the last term: every frame's work
shares the machine's cores).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import highway_env  # noqa: F401  (registers the ids)
import numpy as np
import torch
from torchrl.envs import ExplorationType, set_exploration_type

from envs import make_env
from envs.make import make_raw_env, scenario_config
from envs.scenarios import get_scenario
from expertad.errors import EXIT_BAD_INPUT, InputError
from policies import make_actor_critic, model_of
from trainers.common.cli import compose_config
from trainers.config import plain_config, validate_config
from trainers.rl.envs import make_env_fns, make_probe_env_fn
from trainers.rl.learner import make_collector, shutdown_collector
from trainers.rl.loop import train_ppo

LIGHT_MODEL = ["model.d_model=32", "model.heads=2", "model.tau=16", "model.planner_hidden=64", "model.bev_hidden=8"]


def raw_env_rate(scenario: str, steps: int, seed: int) -> float:
    env = make_raw_env(scenario)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        action = env.unwrapped.get_available_actions() if hasattr(env.unwrapped, "get_available_actions") else None
        a = int(rng.choice(action)) if action else int(rng.integers(env.action_space.n))
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def torchrl_env_rate(scenario: str, steps: int, seed: int) -> float:
    torch.manual_seed(seed)
    env = make_env(scenario, seed=seed)
    try:
        env.rollout(3, break_when_any_done=False)  # warm-up
        t0 = time.perf_counter()
        env.rollout(steps, break_when_any_done=False)
        return steps / (time.perf_counter() - t0)
    finally:
        env.close()


def ppo_overrides(run_dir: str, scenario: str, frames: int, workers: int, args) -> list[str]:
    """The trainer's config overrides of one PPO row."""
    return [
        f"run_dir={run_dir}", f"env.scenarios=[{scenario}]", f"seed={args.seed}",
        f"collector.num_workers={workers}", "collector.asynchronous=true",
        f"collector.envs_per_worker={args.envs_per_worker}",
        f"collector.frames_per_batch={args.frames_per_batch}",
        f"train.total_frames={frames}", "train.warmup_frames=0", "train.actor_ramp_frames=0",
        f"optim.num_epochs={args.epochs}", f"optim.mini_batch_size={args.mini_batch_size}",
        "logger.eval_interval_frames=0", "logger.backend=none", "logger.progress_bar=false",
        f"checkpoint.interval_frames={10 * frames}", "resume=false", "loss.kl_bc_coeff=0",
    ] + (LIGHT_MODEL if args.light else [])


def check_options(args) -> None:
    """Refuse bad options before the first row runs (InputError / ConfigError naming the value):
    the scenario, and both PPO rows' trainer configs."""
    get_scenario(args.scenario)
    for workers in (1, 2):
        validate_config(compose_config("ppo_finetune", ppo_overrides("unused", args.scenario, args.frames, workers, args)),
                        "ppo")


def rows_actor(cfg, env):
    """The actor the PPO rows train, in collection mode (deterministic routing, eval), built from
    `cfg.model` on `env`'s specs (the caller seeds the global RNG and sets the thread count)."""
    actor, _ = make_actor_critic(env, plain_config(cfg.model))
    model_of(actor).set_router_noise(False)
    return actor.eval()


def collector_rate(scenario: str, frames: int, args) -> float:
    """Frames/s of one PPO row's worker alone (module docstring): the trainer's collector, in-process
    and sync, over the 1-worker row's envs and model, steady state (the first batch excluded)."""
    overrides = [o for o in ppo_overrides("unused", scenario, frames, 1, args)
                 if not o.startswith("collector.asynchronous")] + ["collector.asynchronous=false"]
    cfg = compose_config("ppo_finetune", overrides)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    probe = make_probe_env_fn(cfg)()
    try:
        actor = rows_actor(cfg, probe)
    finally:
        probe.close()
    collector = make_collector(cfg, make_env_fns(cfg), actor, frames + int(cfg.collector.frames_per_batch))
    try:
        batches = iter(collector)
        next(batches)  # start-up and the first batch
        t0, n_frames = time.perf_counter(), 0
        for batch in batches:
            n_frames += batch.numel()
        return n_frames / (time.perf_counter() - t0)
    finally:
        shutdown_collector(collector)


def ppo_rate(scenario: str, frames: int, workers: int, args) -> dict:
    with tempfile.TemporaryDirectory() as run_dir:
        summary = train_ppo(compose_config("ppo_finetune", ppo_overrides(run_dir, scenario, frames, workers, args)))
    m = summary["last_metrics"]
    updates = summary["timings"]["update_s"]
    # the median update of the steady-state batches (the first one warms up)
    return {"fps": float(m.get("time/fps_steady", m["time/fps_total"])),
            "update_s": float(statistics.median(updates[1:] or updates))}


def policy_forward_ms(scenario: str, batch: int, args) -> float:
    """Median time [ms] of one collection-mode actor forward on `batch` observations (the model the
    PPO rows train, 1 torch thread, no grad, deterministic routing)."""
    cfg = compose_config("ppo_finetune", LIGHT_MODEL if args.light else [])
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    env = make_env(scenario, seed=args.seed)
    actor = rows_actor(cfg, env)
    td = env.reset()
    env.close()
    td = td.expand(batch).clone() if batch > 1 else td
    times = []
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for i in range(23):
            t0 = time.perf_counter()
            actor(td.clone(False))
            if i >= 3:
                times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def sb3_rate(scenario: str, frames: int, args) -> float | None:
    try:  # the optional `bench` extra
        from stable_baselines3 import PPO
    except ImportError:
        return None
    torch.set_num_threads(1)
    # make_raw_env's observation is empty (the cheap baseline); SB3 gets highway-env's Kinematics.
    sc = get_scenario(scenario)
    config = scenario_config(sc)
    config["observation"] = {"type": "Kinematics"}
    env = gym.make(sc.env_id, config=config, disable_env_checker=True)
    model = PPO("MlpPolicy", env, n_steps=args.frames_per_batch, batch_size=args.mini_batch_size,
                n_epochs=args.epochs, device="cpu", seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.frames_per_batch)  # warm-up batch
    t0 = time.perf_counter()
    model.learn(total_timesteps=frames, reset_num_timesteps=False)
    rate = frames / (time.perf_counter() - t0)
    env.close()
    return rate


def frame_costs(med: dict[str, float], update_s: float, forward_ms: float, args) -> dict[str, float]:
    """Per-frame costs [ms] and the frames/s bounds they imply (module docstring)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    env_ms = 1e3 / med["torchrl"]
    forward_share_ms = forward_ms / args.envs_per_worker  # one batched forward serves envs_per_worker frames
    worker_ms = 1e3 / med["collector"]  # measured: env steps + policy + the collector's own work
    update_ms = 1e3 * update_s / args.frames_per_batch

    def bound(workers: int) -> float:
        # W workers, one trainer (single-threaded); every frame's work shares min(cores, W + 1) cores
        return min(workers * 1e3 / worker_ms, 1e3 / update_ms, min(cores, workers + 1) * 1e3 / (worker_ms + update_ms))

    ppo1_bound, ppo2_bound = bound(1), bound(2)
    return {"cores": cores, "raw_ms": 1e3 / med["raw"], "env_ms": env_ms, "forward_ms": forward_share_ms,
            "collector_overhead_ms": worker_ms - env_ms - forward_share_ms,
            "update_ms": update_ms, "worker_ms": worker_ms, "ppo1_bound": ppo1_bound, "ppo2_bound": ppo2_bound}


def repeat_ratios(rows: dict[str, list[float]], updates: dict[str, list[float]], forward: list[float],
                  args) -> dict[str, list[float]]:
    """The report's ratios, one value per repeat, each from that repeat's own rows (its bound from
    its own collector and update figures)."""
    out: dict[str, list[float]] = {}
    for r in range(len(rows["ppo1"])):
        row = {k: v[r] for k, v in rows.items() if len(v) > r}
        bound = frame_costs(row, updates["ppo1"][r], forward[r], args)["ppo1_bound"]
        values = {"ppo1 / raw": row["ppo1"] / row["raw"], "ppo1 / collector alone": row["ppo1"] / row["collector"],
                  "ppo1 / its bound": row["ppo1"] / bound, "ppo2 / ppo1": row["ppo2"] / row["ppo1"]}
        if "sb3" in row:
            values.update({"ppo1 / sb3": row["ppo1"] / row["sb3"], "ppo2 / sb3": row["ppo2"] / row["sb3"]})
        for name, value in values.items():
            out.setdefault(name, []).append(value)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="expertad-bench throughput", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="highway")
    p.add_argument("--frames", type=int, default=768, help="PPO / SB3 frames per measurement")
    p.add_argument("--env-steps", type=int, default=300, help="steps per raw env measurement")
    p.add_argument("--frames-per-batch", type=int, default=128)
    p.add_argument("--mini-batch-size", type=int, default=64)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--envs-per-worker", type=int, default=4,
                   help="envs per collector worker (SerialEnv; the worker's policy runs on all at once)")
    p.add_argument("--light", action="store_true", help="light model (d_model 32) instead of the default")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--no-sb3", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="write the figures to this file")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.frames < 2 * args.frames_per_batch:
        print("expertad-bench throughput: --frames must be at least 2 x --frames-per-batch", file=sys.stderr)
        return 2
    try:
        check_options(args)
    except InputError as err:
        print(f"expertad-bench throughput: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    rows: dict[str, list[float]] = {k: [] for k in ("raw", "torchrl", "collector", "ppo1", "ppo2", "sb3")}
    updates: dict[str, list[float]] = {"ppo1": [], "ppo2": []}
    forward: list[float] = []
    for rep in range(args.repeats):
        forward.append(policy_forward_ms(args.scenario, args.envs_per_worker, args))
        rows["raw"].append(raw_env_rate(args.scenario, args.env_steps, args.seed + rep))
        rows["torchrl"].append(torchrl_env_rate(args.scenario, args.env_steps, args.seed + rep))
        for workers in (1, 2):
            r = ppo_rate(args.scenario, args.frames, workers, args)
            rows[f"ppo{workers}"].append(r["fps"])
            updates[f"ppo{workers}"].append(r["update_s"])
        rows["collector"].append(collector_rate(args.scenario, args.frames, args))
        if not args.no_sb3:
            s = sb3_rate(args.scenario, args.frames, args)
            if s is not None:
                rows["sb3"].append(s)
        print(f"repeat {rep + 1}/{args.repeats}: " + ", ".join(f"{k} {v[-1]:.1f}" for k, v in rows.items() if v),
              file=sys.stderr)
    med = {k: statistics.median(v) for k, v in rows.items() if v}
    labels = {
        "raw": "raw gym env.step (random actions)",
        "torchrl": "torchrl make_env step (obs builder, random)",
        "collector": "collector alone, 1 worker's envs + policy",
        "ppo1": "PPO training, 1 worker (async)",
        "ppo2": "PPO training, 2 workers (async)",
        "sb3": "SB3 PPO MlpPolicy on raw gym env",
    }
    model = "light (d_model 32)" if args.light else "default Expert-ADS"
    print(f"\nthroughput on {args.scenario}: {model}, {args.envs_per_worker} envs per worker, "
          f"frames_per_batch {args.frames_per_batch}, "
          f"{args.epochs} epochs x minibatch {args.mini_batch_size}; medians of {args.repeats} interleaved repeats")
    print(f"{'':46s} {'frames/s':>9s}")
    for key, label in labels.items():
        if key in med:
            print(f"{label:46s} {med[key]:9.1f}")
    costs = frame_costs(med, statistics.median(updates["ppo1"]), statistics.median(forward), args)
    per_repeat = repeat_ratios(rows, updates, forward, args)
    # each ratio is the median of its per-repeat ratios: both sides measured minutes apart in the
    # same repeat, so the machine's drift between repeats cancels
    ratios = {name: statistics.median(values) for name, values in per_repeat.items()}
    targets = {"ppo1 / its bound": 0.9, "ppo2 / sb3": 1.5}  # issue 15
    for name, value in ratios.items():
        target = targets.get(name)
        verdict = "" if target is None else f"  (target >= {target}: {'met' if value >= target else 'NOT met'})"
        each = ", ".join(f"{v:.2f}" for v in per_repeat[name])
        print(f"{name:46s} {value:9.2f}{verdict}  [per repeat: {each}]")
    print(f"{'median update time per batch, 1 / 2 workers [s]':46s} "
          f"{statistics.median(updates['ppo1']):.2f} / {statistics.median(updates['ppo2']):.2f}")
    print(f"\nper-frame costs [ms]: raw env.step {costs['raw_ms']:.2f}, worker {costs['worker_ms']:.2f} (collector "
          f"alone: torchrl env step {costs['env_ms']:.2f} + policy forward {costs['forward_ms']:.2f} (batch "
          f"{args.envs_per_worker} / {args.envs_per_worker}) + collector {costs['collector_overhead_ms']:.2f}), "
          f"update {costs['update_ms']:.2f} (1 worker)")
    print(f"bounds on {costs['cores']} cores: ppo1 <= {costs['ppo1_bound']:.1f} frames/s, ppo2 <= "
          f"{costs['ppo2_bound']:.1f} frames/s (min(W / worker, 1 / update, min(cores, W + 1) / (worker + update)))")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "runs": rows, "medians": med, "ratios": ratios,
                                               "ratios_per_repeat": per_repeat, "update_s": updates,
                                               "forward_ms": forward, "costs": costs},
                                              indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

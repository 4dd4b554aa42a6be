"""The PPO fine-tuning loop of `python trainers/ppo_finetune.py` (see that script for the design).

    summary = train_ppo(cfg)                       # cfg: the composed configs/ppo_finetune.yaml

A library function so that the entry point, the tests and `expertad-bench throughput` run the same
loop; the config schema is trainers/config/schema.py (PPOConfig).
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable

import torch
from omegaconf import DictConfig
from tqdm import tqdm

from expertad.contract import OBS_KEYS
from envs.exits import signals_seen
from envs.observation import ObservationConfig
from expertad.functional import expert_load
from policies import core_of, load_policy, make_actor_critic, model_of, policy_from_checkpoint, save_policy
from policies.checkpoint import get_rng_state, load_checkpoint, set_rng_state
from trainers.common.logging import close_logger, make_logger
from trainers.config import plain_config, validate_config
from trainers.evaluation.runner import PolicySpec, evaluate_policies
from trainers.rl.diagnostics import episode_stats, rollout_explained_variance
from trainers.rl.envs import env_overrides, make_env_fns, make_probe_env_fn, scenario_list
from trainers.rl.learner import (
    EnvironmentFailure,
    WorkerDied,
    frozen_copy,
    make_advantage,
    make_collector,
    make_loss,
    make_optimizer,
    push_weights,
    set_requires_grad,
    shutdown_collector,
    split_parameters,
)
from trainers.rl.schedules import actor_lr_scale, anneal_scale, decaying_coeff_at
from trainers.rl.update import ppo_epochs


def log(msg: str) -> None:
    tqdm.write(f"[ppo] {msg}", file=sys.stderr)


def _resolve_model_source(cfg) -> tuple[Path | None, dict | None, dict | None, dict]:
    """(checkpoint to load the policy from, its tensors, its meta, the model config to validate):
    last.pt when resuming, else `init`, else the config's `model` (from scratch). Each file is read once."""
    last = Path(cfg.run_dir) / "checkpoints" / "last.pt"
    if cfg.resume and last.exists():
        tensors, meta = load_checkpoint(last, kind="ppo")
        return last, tensors, meta, meta["model_cfg"]
    if cfg.init:
        tensors, meta = load_checkpoint(cfg.init)
        return Path(cfg.init), tensors, meta, meta["model_cfg"]
    return None, None, None, plain_config(cfg.model)


def evaluate_checkpoint(path: Path, label: str, cfg) -> dict[str, Any]:
    """Closed-loop metrics (trainers/evaluation, definitions in docs/evaluation.md) on held-out seeds."""
    scenarios = cfg.logger.eval_scenarios or scenario_list(cfg)
    # each scenario once: a name repeated in env.scenarios weights the training mixture, not the check
    scenarios = list(dict.fromkeys([scenarios] if isinstance(scenarios, str) else scenarios))
    overrides = env_overrides(cfg)
    results = evaluate_policies(
        [PolicySpec(label, "checkpoint", str(path))], scenarios, int(cfg.logger.eval_episodes),
        int(cfg.logger.eval_seed), overrides, deterministic=True, workers=1, progress=False,
    )
    return results["policies"][label]["overall"]


def train_ppo(cfg: DictConfig, env_factory: Callable[..., Any] | None = None) -> dict[str, Any]:
    """Run (or resume) a fine-tune; returns a summary dict. `env_factory(scenario, seed=...,
    collision_penalty=..., overrides=...)` replaces envs.make.env_factory (tests); it is also given
    `goal_bonus=...` when `env.goal_bonus` > 0 and `lane_shaping=...` when `env.lane_shaping` > 0."""
    # ---------------------------------------------------------------- config, before any env
    source, source_tensors, source_meta, model_cfg = _resolve_model_source(cfg)
    validate_config(cfg, "ppo", model_cfg)
    run_dir = Path(cfg.run_dir)
    ckpt_dir = run_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    resuming = source is not None and source.name == "last.pt" and source.parent == ckpt_dir
    torch.manual_seed(int(cfg.seed))
    config_dict = plain_config(cfg)

    # ---------------------------------------------------------------- policy
    # the observation the init checkpoint's model reads (its sizes, the agents' turn intent); default from scratch
    obs_config = ObservationConfig.from_shapes(source_meta["obs_spec"]) if source_meta is not None else None
    env_fns = make_env_fns(cfg, env_factory, obs_config)
    probe_env = make_probe_env_fn(cfg, env_factory, obs_config)()  # one env's specs for the policy; closed before the workers start
    try:
        if source is not None:
            actor, critic = policy_from_checkpoint(source, source_tensors, source_meta, probe_env)
        else:
            actor, critic = make_actor_critic(probe_env, model_cfg)
        anchor = None
        if float(cfg.loss.kl_bc_coeff) > 0:
            if cfg.init:
                # the init file is read again only when resuming (the source is then last.pt)
                bc_actor = load_policy(cfg.init, probe_env)[0] if resuming else \
                    policy_from_checkpoint(source, source_tensors, source_meta, probe_env)[0]
                anchor = frozen_copy(bc_actor)
                model_of(anchor).set_router_noise(False)
            else:
                log("loss.kl_bc_coeff > 0 but no init checkpoint: the KL-to-BC anchor is off")
        obs_shapes = {k: tuple(probe_env.observation_spec[k].shape) for k in OBS_KEYS}
    finally:
        probe_env.close()
    model = model_of(actor)
    model.set_router_noise(False)  # deterministic routing in collection and update
    value_trunk_grad = cfg.loss.get("value_trunk_grad")
    if value_trunk_grad is None:  # auto: keep a fine-tuned policy's trunk out of the critic's reach
        value_trunk_grad = not cfg.init  # (from the config, not the source: a resume keeps the setting)
    model.set_value_trunk_grad(bool(value_trunk_grad))
    actor.eval()
    critic.eval()
    if resuming:
        log(f"resuming from {source}")
    elif source is not None:
        log(f"fine-tuning {source_meta['kind']} checkpoint {source} ({source_meta['model_kind']})")
    else:
        log("no init checkpoint: training from scratch (random initial policy)")

    actor_params, critic_params = split_parameters(actor, critic, obs_shapes)
    loss_module = make_loss(cfg, actor)
    if anchor is None:
        loss_module.kl_bc_coeff.fill_(0.0)
    adv_module = make_advantage(cfg, critic)
    optimizer = make_optimizer(cfg, actor_params, critic_params)

    counters = {"frames": 0, "iterations": 0, "best_driving_score": None, "evals": 0}
    if resuming:
        optimizer.load_state_dict(source_tensors["optim"])
        counters.update(source_meta["counters"])
        set_rng_state(source_tensors["rng"])

    def save_last(interrupted: bool = False) -> Path:
        return save_policy(
            ckpt_dir / "last.pt", actor, kind="ppo",
            counters={**counters, "interrupted": interrupted},
            config={**config_dict, "init": str(cfg.init) if cfg.init else None},
            extra_tensors={"optim": optimizer.state_dict(), "rng": get_rng_state()},
        )

    def run_eval() -> dict[str, float]:
        frames = counters["frames"]
        cand = ckpt_dir / "eval" / f"frames_{frames:08d}.pt"
        save_policy(cand, actor, kind="ppo", counters=dict(counters), config=config_dict)
        t0 = time.perf_counter()
        summary = evaluate_checkpoint(cand, f"ppo@{frames}", cfg)
        counters["evals"] += 1
        ds = float(summary["driving_score"])
        out = {f"eval/{k}": float(summary[k]) for k in
               ("driving_score", "mean_return", "collision_rate", "success_rate", "route_completion", "mean_speed")}
        out["time/eval"] = time.perf_counter() - t0
        best = counters["best_driving_score"]
        if best is None or ds > best:
            counters["best_driving_score"] = ds
            os.replace(cand, ckpt_dir / "best.pt")
            log(f"eval @ {frames} frames: DS {ds:.3f} (new best -> best.pt), return {out['eval/mean_return']:.2f}, "
                f"collisions {out['eval/collision_rate']:.2f}")
        else:
            cand.unlink()
            log(f"eval @ {frames} frames: DS {ds:.3f} (best {best:.3f}), return {out['eval/mean_return']:.2f}, "
                f"collisions {out['eval/collision_rate']:.2f}")
        return out

    # ---------------------------------------------------------------- logger
    logger = make_logger(cfg.logger, run_dir)

    def log_metrics(metrics: dict[str, float]) -> None:
        if logger is not None:
            for name, value in metrics.items():
                if value is not None and math.isfinite(value):
                    logger.log_scalar(name, value, step=counters["frames"])

    total_frames = int(cfg.train.total_frames)
    remaining = total_frames - int(counters["frames"])
    if remaining <= 0:
        log(f"nothing to do: {counters['frames']} frames done >= train.total_frames={total_frames}")
        return {"counters": counters, "interrupted": False}
    eval_every = int(cfg.logger.eval_interval_frames)
    if eval_every and counters["frames"] == 0 and counters["evals"] == 0 and cfg.logger.get("eval_at_start", True):
        log_metrics(run_eval())  # the initial (BC) policy is the first best.pt candidate

    # ---------------------------------------------------------------- collector
    reseed = bool(cfg.collector.reset_at_each_iter) and not cfg.collector.asynchronous
    warmup = int(cfg.train.warmup_frames)
    pbar = tqdm(total=total_frames, initial=int(counters["frames"]), unit="f", desc="ppo",
                disable=None if cfg.logger.progress_bar else True,  # None: no bar unless stderr is a terminal
                file=sys.stderr, dynamic_ncols=True)
    interrupted = False
    last_ckpt_frames = int(counters["frames"])
    t_start = time.perf_counter()
    frames_at_start = int(counters["frames"])
    metrics: dict[str, float] = {}
    t_first, frames_first = None, 0
    timings: dict[str, list[float]] = {"collect_s": [], "update_s": []}  # per batch, for the summary

    def rollout_failure(err: BaseException) -> BaseException:
        """What a collector error means: the interrupt, if a signal arrived (Ctrl-C reaches the
        worker processes too, and the trainer may see a worker die of it before its own handler
        raises, or torchrl may wrap the KeyboardInterrupt); else an env that failed."""
        seen = signals_seen()
        if seen.signum is not None:
            return KeyboardInterrupt(f"signal {seen.signum}; then {type(err).__name__}: {err}")
        return env_failure(err)

    def env_failure(err: BaseException) -> EnvironmentFailure:
        last = ckpt_dir / "last.pt"
        kept = f"last checkpoint left intact: {last}" if last.exists() else "no checkpoint written yet"
        return EnvironmentFailure(
            f"environment failed during a rollout after {counters['frames']} training frames "
            f"(scenarios {scenario_list(cfg)}): {type(err).__name__}: {err}; training stopped, {kept}")

    collector = None
    try:
        collector = make_collector(cfg, env_fns, actor, remaining)
        if reseed:
            collector.set_seed(int(cfg.seed) + 7919 * int(counters["iterations"]))
        iterator = iter(collector)
        while counters["frames"] < total_frames:
            t_iter = time.perf_counter()
            try:
                data = next(iterator)
            except StopIteration:
                break
            except KeyboardInterrupt:
                raise
            except Exception as err:  # an env (or worker) died mid-rollout
                raise rollout_failure(err) from err
            t_collected = time.perf_counter()
            frames_before = int(counters["frames"])
            n_frames = data.numel()

            # ---- schedules (functions of the frame counter: resume follows the same curve)
            in_warmup = frames_before < warmup
            set_requires_grad(actor_params, not in_warmup)
            a_scale = actor_lr_scale(frames_before, warmup, int(cfg.train.actor_ramp_frames))
            g_scale = anneal_scale(frames_before, total_frames, bool(cfg.optim.anneal_lr))
            for group in optimizer.param_groups:
                group["lr"] = group["base_lr"] * g_scale * (a_scale if group["name"] == "actor" else 1.0)
            if anchor is not None:
                loss_module.kl_bc_coeff.fill_(decaying_coeff_at(frames_before, float(cfg.loss.kl_bc_coeff), warmup,
                                                                 int(cfg.loss.kl_bc_decay_frames)))
            teacher_coeff = float(cfg.loss.get("teacher_coeff", 0.0))
            if teacher_coeff > 0:
                loss_module.teacher_coeff.fill_(decaying_coeff_at(frames_before, teacher_coeff, warmup,
                                                                  int(cfg.loss.teacher_decay_frames)))

            # ---- advantages, BC logits
            # GAE: the root values are the actor's of the collection (ACTOR_VALUE_KEY, the current
            # weights when collection is synchronous), the critic evaluates the next observations
            # that follow no root; `state_value` is written at the root and in `next` alike.
            with torch.no_grad():
                adv_module(data)
                if cfg.loss.value_norm:  # PopArt: statistics of this batch's targets, outputs preserved
                    model.update_value_normalizer(data.get("value_target"), float(cfg.loss.value_norm_beta))
                if anchor is not None:
                    core = core_of(anchor)
                    logits = core(*[data.get(k) for k in OBS_KEYS])[core.out_keys.index("logits")]
                    data.set("bc_logits", logits)
            metrics = episode_stats(data)
            metrics["train/explained_variance_rollout"] = rollout_explained_variance(data.get("state_value"),
                                                                                    data.get("value_target"))
            if "expert_mask" in data.keys():
                load = expert_load(data.get("expert_mask"))  # shares of all assignments, summing to 1
                for i, value in enumerate(load.tolist()):
                    metrics[f"train/expert_load_{i}"] = value
                metrics["train/routing_entropy"] = float(data.get("routing_entropy").float().mean())

            # ---- PPO epochs (trainers/rl/update.py)
            averages = ppo_epochs(data, loss_module, optimizer, num_epochs=int(cfg.optim.num_epochs),
                                  mini_batch_size=int(cfg.optim.mini_batch_size),
                                  max_grad_norm=float(cfg.optim.max_grad_norm),
                                  recompute_advantage=adv_module.recompute if cfg.loss.recompute_advantage else None)
            t_pushed = time.perf_counter()
            try:
                push_weights(collector)
            except WorkerDied as err:  # a worker's env raised while the trainer was updating
                raise rollout_failure(err) from err
            t_updated = time.perf_counter()

            counters["frames"] = frames_before + n_frames
            counters["iterations"] += 1
            if reseed:
                collector.set_seed(int(cfg.seed) + 7919 * int(counters["iterations"]))
            # the same name as BC's log where it is the same quantity (train/switch: the unweighted
            # switch loss; train/loss: the total loss)
            names = {"kl_approx": "approx_kl", "switch_loss": "switch"}
            for key, value in averages.items():
                metrics[f"train/{names.get(key, key)}"] = value
            metrics["train/loss"] = sum(metrics.get(f"train/{k}", 0.0) for k in
                                              ("loss_objective", "loss_critic", "loss_entropy", "loss_switch",
                                               "loss_kl_bc", "loss_teacher"))
            metrics["train/actor_lr"] = optimizer.param_groups[0]["lr"]
            metrics["train/critic_lr"] = optimizer.param_groups[1]["lr"]
            metrics["train/kl_bc_coeff"] = float(loss_module.kl_bc_coeff)
            metrics["train/teacher_coeff"] = float(loss_module.teacher_coeff)
            metrics["train/warmup"] = float(in_warmup)
            timings["collect_s"].append(t_collected - t_iter)
            timings["update_s"].append(t_updated - t_collected)
            metrics["time/collect"] = timings["collect_s"][-1]
            metrics["time/update"] = timings["update_s"][-1]
            metrics["time/push_weights"] = t_updated - t_pushed  # part of time/update
            metrics["time/fps"] = n_frames / max(t_updated - t_iter, 1e-9)
            metrics["time/fps_total"] = (counters["frames"] - frames_at_start) / max(t_updated - t_start, 1e-9)
            if t_first is None:
                # steady state: from the end of the first batch's update on. Each later batch adds its
                # frames and its wait + update; start-up, the first batch and its update are excluded
                # (timing from the first batch's arrival counted one update more than its frames).
                t_first, frames_first = t_updated, counters["frames"]
            if counters["frames"] > frames_first:
                metrics["time/fps_steady"] = (counters["frames"] - frames_first) / max(t_updated - t_first, 1e-9)

            crossed_eval = eval_every and (counters["frames"] // eval_every > frames_before // eval_every
                                           or counters["frames"] >= total_frames)
            if crossed_eval:
                metrics.update(run_eval())
            log_metrics(metrics)
            if counters["frames"] - last_ckpt_frames >= int(cfg.checkpoint.interval_frames) or \
                    counters["frames"] >= total_frames:
                save_last()
                last_ckpt_frames = counters["frames"]
            pbar.update(n_frames)
            postfix = {"R": metrics.get("train/episode_reward"), "coll": metrics.get("train/collision_rate"),
                       "kl": metrics.get("train/approx_kl"), "clip": metrics.get("train/clip_fraction"),
                       "ev": metrics.get("train/explained_variance"), "fps": metrics["time/fps"]}
            pbar.set_postfix({k: f"{v:.3g}" for k, v in postfix.items() if v is not None}, refresh=False)
    except KeyboardInterrupt:
        interrupted = True
        path = save_last(interrupted=True)
        log(f"interrupted: final checkpoint {path} at {counters['frames']} frames")
    finally:
        pbar.close()
        try:
            if collector is not None:
                shutdown_collector(collector)  # keeps the thread count (torchrl raises it)
        except Exception as err:  # pragma: no cover - best effort after a failure
            log(f"collector shutdown: {type(err).__name__}: {err}")
        close_logger(logger)
    if not interrupted and counters["frames"] > last_ckpt_frames:
        save_last()
    return {"counters": dict(counters), "interrupted": interrupted, "last_metrics": metrics,
            "timings": timings, "checkpoint": str(ckpt_dir / "last.pt")}

"""Factories and helpers of the PPO fine-tuning script (TorchRL sota layout: `utils_<domain>.py`).

`trainers/ppo_finetune.py` reads top to bottom; everything it builds is made here, by `make_*`
functions that the tests and the throughput benchmark use too, so nothing is built differently
between training, testing and benchmarking.
"""

from __future__ import annotations

import copy
import functools
import math
from typing import Any, Callable, Mapping, Sequence

import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn

__all__ = [
    "ConfigError",
    "EnvironmentFailure",
    "validate_config",
    "plain_config",
    "make_env_fns",
    "make_probe_env_fn",
    "make_policy",
    "make_collector",
    "make_advantage",
    "make_loss",
    "make_optimizer",
    "split_parameters",
    "actor_lr_scale",
    "kl_bc_coeff_at",
    "set_requires_grad",
    "episode_stats",
]


class ConfigError(ValueError):
    """A bad configuration value; the message names the key, the value and what was expected."""


class EnvironmentFailure(RuntimeError):
    """An environment raised during a rollout; training stopped, the last checkpoint is intact."""


# --------------------------------------------------------------------------------------------
# Configuration


def plain_config(cfg: DictConfig | Mapping[str, Any]) -> dict[str, Any]:
    """The config as a plain JSON-serialisable dict (interpolations resolved, hydra node dropped)."""
    if isinstance(cfg, DictConfig):
        out = OmegaConf.to_container(cfg, resolve=True)
    else:
        out = copy.deepcopy(dict(cfg))
    out.pop("hydra", None)
    return out


def _get(cfg, dotted: str):
    node = cfg
    for part in dotted.split("."):
        if node is None or part not in node:
            raise ConfigError(f"config lacks {dotted!r} (see configs/ppo_finetune.yaml)")
        node = node[part]
    return node


def validate_config(cfg, model_cfg: Mapping[str, Any] | None = None) -> None:
    """Reject bad values before any env or worker starts. `model_cfg`: the model config that will be
    built (the checkpoint's with `init`, else `cfg.model`); validated by expertad.ModelConfig."""
    problems: list[str] = []

    def need(dotted: str, ok: Callable[[Any], bool], expected: str) -> None:
        try:
            value = _get(cfg, dotted)
        except ConfigError as err:
            problems.append(str(err))
            return
        try:
            good = ok(value)
        except TypeError:
            good = False
        if not good:
            problems.append(f"{dotted}={value!r}: expected {expected}")

    def is_int(v) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    def is_num(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    need("train.total_frames", lambda v: is_int(v) and v > 0, "a positive integer")
    need("train.warmup_frames", lambda v: is_int(v) and v >= 0, "an integer >= 0")
    need("train.actor_ramp_frames", lambda v: is_int(v) and v >= 0, "an integer >= 0")
    need("collector.frames_per_batch", lambda v: is_int(v) and v > 0, "a positive integer")
    need("collector.num_workers", lambda v: is_int(v) and v >= 1, "an integer >= 1")
    per = cfg.collector.get("envs_per_worker")  # absent: 1 (configs written before the key existed)
    if per is not None:
        need("collector.envs_per_worker", lambda v: is_int(v) and v >= 1, "an integer >= 1")
    per = per if is_int(per) and per >= 1 else 1  # (a bad value is reported above; the checks below use 1)
    need("collector.async", lambda v: isinstance(v, bool), "true or false")
    need("collector.reset_at_each_iter", lambda v: isinstance(v, bool), "true or false")
    need("collector.max_frames_per_traj", lambda v: is_int(v) and (v == -1 or v > 0), "-1 or a positive integer")
    need("optim.num_epochs", lambda v: is_int(v) and v >= 1, "an integer >= 1")
    need("optim.mini_batch_size", lambda v: is_int(v) and v >= 1, "a positive integer")
    need("optim.actor_lr", lambda v: is_num(v) and v > 0, "a positive number")
    need("optim.critic_lr", lambda v: is_num(v) and v > 0, "a positive number")
    need("optim.weight_decay", lambda v: is_num(v) and v >= 0, "a number >= 0")
    need("optim.eps", lambda v: is_num(v) and v > 0, "a positive number")
    need("optim.max_grad_norm", lambda v: is_num(v) and v > 0, "a positive number")
    need("loss.gamma", lambda v: is_num(v) and 0 < v <= 1, "a number in (0, 1]")
    need("loss.gae_lambda", lambda v: is_num(v) and 0 <= v <= 1, "a number in [0, 1]")
    need("loss.clip_epsilon", lambda v: is_num(v) and 0 < v < 1, "a number in (0, 1)")
    for name in ("entropy_coeff", "critic_coeff", "switch_coeff", "kl_bc_coeff"):
        need(f"loss.{name}", lambda v: is_num(v) and v >= 0, "a number >= 0")
    need("loss.kl_bc_decay_frames", lambda v: is_int(v) and v >= 0, "an integer >= 0")
    need("loss.loss_critic_type", lambda v: v in ("l1", "l2", "smooth_l1"), "one of l1, l2, smooth_l1")
    need("env.collision_penalty", lambda v: is_num(v) and v >= 0, "a number >= 0")
    need("logger.eval_interval_frames", lambda v: is_int(v) and v >= 0, "an integer >= 0 (0 disables)")
    need("logger.eval_episodes", lambda v: is_int(v) and v >= 1, "a positive integer")
    need("checkpoint.interval_frames", lambda v: is_int(v) and v > 0, "a positive integer")
    need("logger.backend", lambda v: v in (None, "csv"), "csv or null")

    try:
        fpb, mbs = _get(cfg, "collector.frames_per_batch"), _get(cfg, "optim.mini_batch_size")
        workers, is_async = _get(cfg, "collector.num_workers"), _get(cfg, "collector.async")
        if is_int(fpb) and is_int(mbs) and is_int(workers) and fpb > 0 and mbs > 0:
            if mbs > fpb:  # one update per collected batch of frames_per_batch frames
                problems.append(f"optim.mini_batch_size={mbs}: expected <= collector.frames_per_batch={fpb}")
            # each batch holds whole env steps: frames_per_batch / (envs stepped together) steps per env
            together = per if is_async else per * workers
            if fpb % together:
                what = "collector.envs_per_worker" if is_async or workers == 1 else \
                    "collector.num_workers x collector.envs_per_worker"
                problems.append(f"collector.frames_per_batch={fpb}: expected a multiple of {what}={together}")
    except ConfigError:
        pass

    try:
        scenarios = _get(cfg, "env.scenarios")
        if isinstance(scenarios, str):
            scenarios = [scenarios]
        scenarios = list(scenarios)
        if not scenarios:
            problems.append("env.scenarios=[]: expected at least one scenario name")
        from envs.scenarios import get_scenario

        workers = cfg.collector.get("num_workers")
        if isinstance(workers, int) and 0 < workers * per < len(scenarios):
            problems.append(
                f"env.scenarios has {len(scenarios)} scenarios but collector.num_workers={workers} x "
                f"collector.envs_per_worker={per} = {workers * per} envs: each env drives one scenario "
                f"(env k: scenarios[k % {len(scenarios)}]); expected at least {len(scenarios)} envs"
            )

        for name in scenarios:
            try:
                get_scenario(name)
            except ValueError as err:
                problems.append(f"env.scenarios: {err}")
        evals = cfg.logger.get("eval_scenarios")
        for name in [evals] if isinstance(evals, str) else list(evals or []):
            try:
                get_scenario(name)
            except ValueError as err:
                problems.append(f"logger.eval_scenarios: {err}")
    except ConfigError as err:
        problems.append(str(err))
    except TypeError:
        problems.append(f"env.scenarios={cfg.env.scenarios!r}: expected a scenario name or a list of names")

    if model_cfg is not None:
        from policies import model_config

        try:
            model_config(model_cfg)
        except (ValueError, TypeError) as err:
            where = "the init checkpoint's model_cfg" if cfg.get("init") else "model"
            problems.append(f"{where}: {err}")

    if problems:
        raise ConfigError("invalid PPO config:\n  " + "\n  ".join(problems))


def scenario_list(cfg) -> list[str]:
    scenarios = cfg.env.scenarios
    return [scenarios] if isinstance(scenarios, str) else list(scenarios)


# --------------------------------------------------------------------------------------------
# Environments


def _env_slot_fns(cfg, env_factory: Callable[..., Any] | None) -> list[Callable[[], Any]]:
    """One picklable single-env constructor per env slot k = worker * envs_per_worker + j;
    slot k drives scenarios[k % len(scenarios)] with seed `seed + 1000 k`."""
    if env_factory is None:
        from envs.make import env_factory  # one torch thread, then envs.make_env
    scenarios = scenario_list(cfg)
    overrides = OmegaConf.to_container(cfg.env.overrides, resolve=True) if isinstance(
        cfg.env.overrides, DictConfig) else dict(cfg.env.overrides or {})
    slots = int(cfg.collector.num_workers) * envs_per_worker(cfg)
    return [
        functools.partial(
            env_factory,
            scenarios[k % len(scenarios)],
            seed=int(cfg.seed) + 1000 * k,
            collision_penalty=float(cfg.env.collision_penalty),
            overrides=overrides,
        )
        for k in range(slots)
    ]


def envs_per_worker(cfg) -> int:
    return int(cfg.collector.get("envs_per_worker", 1) or 1)


def serial_env(fns: Sequence[Callable[[], Any]]):
    """The envs of one collector worker, stepped one after the other in that worker's process
    (torchrl SerialEnv, batch [n]): the worker's policy runs once per step on all n of them, so its
    fixed per-call cost is shared by n frames."""
    from torchrl.envs import SerialEnv

    return SerialEnv(len(fns), list(fns))


def make_env_fns(cfg, env_factory: Callable[..., Any] | None = None) -> list[Callable[[], Any]]:
    """One picklable env constructor per collector worker. With `collector.envs_per_worker` n > 1,
    a worker's env is a SerialEnv of n slots (batch [n]); with n = 1 it is the single env itself."""
    slots = _env_slot_fns(cfg, env_factory)
    n = envs_per_worker(cfg)
    if n == 1:
        return slots
    return [functools.partial(serial_env, slots[w * n : (w + 1) * n]) for w in range(len(slots) // n)]


def make_probe_env_fn(cfg, env_factory: Callable[..., Any] | None = None) -> Callable[[], Any]:
    """A single (unbatched) env of slot 0: the specs the policy is built from."""
    return _env_slot_fns(cfg, env_factory)[0]


# --------------------------------------------------------------------------------------------
# Policy


def make_policy(cfg, obs_shapes: Mapping, action_spec=None, init_state: Mapping[str, Any] | None = None,
                model_cfg: Mapping[str, Any] | None = None):
    """(actor, critic) with deterministic routing; weights from `init_state` (a model state_dict) if given."""
    from policies import make_actor_critic_from_config, model_of

    actor, critic = make_actor_critic_from_config(model_cfg, obs_shapes, action_spec)
    model = model_of(actor)
    if init_state is not None:
        model.load_state_dict(init_state)
    # PPO: no gate noise, in collection and update alike, so importance ratios are consistent.
    model.set_router_noise(False)
    actor.eval()
    critic.eval()
    return actor, critic


def frozen_copy(actor: nn.Module) -> nn.Module:
    """A frozen copy of the init policy for the KL anchor."""
    anchor = copy.deepcopy(actor)
    for p in anchor.parameters():
        p.requires_grad_(False)
    return anchor.eval()


def split_parameters(actor: nn.Module, critic: nn.Module, obs_shapes: Mapping) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
    """(actor_params, critic_only_params) of a shared-trunk actor/critic.

    Found by probing, not by names: critic-only parameters are those the value depends on and the
    logits do not. Everything else (the trunk, the policy head, unused heads) belongs to the
    actor, and is what the critic warm-up freezes.
    """
    from policies import core_of

    core = core_of(actor)
    from policies import OBS_KEYS

    gen = torch.Generator().manual_seed(0)
    inputs = []
    for key in OBS_KEYS:
        shape = (2, *obs_shapes[key])
        if key == "action_mask":
            inputs.append(torch.ones(shape, dtype=torch.bool))
        else:
            inputs.append(torch.rand(shape, generator=gen))
    params = [p for p in core.parameters() if p.requires_grad]
    outputs = dict(zip(core.out_keys, core(*inputs)))
    logit_grads = torch.autograd.grad(outputs["logits"].sum(), params, allow_unused=True, retain_graph=True)
    value_grads = torch.autograd.grad(outputs["state_value"].sum(), params, allow_unused=True)
    critic_only = [p for p, gl, gv in zip(params, logit_grads, value_grads) if gl is None and gv is not None]
    ids = {id(p) for p in critic_only}
    actor_params = [p for p in params if id(p) not in ids]
    extra = [p for p in critic.parameters() if id(p) not in ids and all(p is not q for q in params)]
    critic_only += extra
    if not critic_only:
        raise ValueError("could not find critic-only parameters (a value head) in the model")
    return actor_params, critic_only


def set_requires_grad(params: Sequence[nn.Parameter], flag: bool) -> None:
    for p in params:
        p.requires_grad_(flag)


# --------------------------------------------------------------------------------------------
# Collector, advantage, loss, optimiser


def make_collector(cfg, env_fns: Sequence[Callable[[], Any]], actor, total_frames: int):
    """`Collector` in-process (1 worker, sync), `MultiSyncCollector` (>1 workers, sync) or
    `MultiAsyncCollector` (async: workers keep collecting while the trainer updates)."""
    from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
    from torchrl.envs import ExplorationType

    fpb = int(cfg.collector.frames_per_batch)
    common = dict(
        frames_per_batch=fpb,
        total_frames=total_frames,
        max_frames_per_traj=int(cfg.collector.max_frames_per_traj),
        exploration_type=ExplorationType.RANDOM,
        reset_at_each_iter=bool(cfg.collector.reset_at_each_iter),
    )
    if not cfg.collector["async"] and len(env_fns) == 1:
        return Collector(env_fns[0], actor, **common)
    cls = MultiAsyncCollector if cfg.collector["async"] else MultiSyncCollector
    return cls(list(env_fns), actor, num_threads=1, num_sub_threads=1, **common)


def make_advantage(cfg, critic):
    from torchrl.objectives.value import GAE

    return GAE(gamma=float(cfg.loss.gamma), lmbda=float(cfg.loss.gae_lambda), value_network=critic,
               average_gae=False, shifted=False, deactivate_vmap=True)  # the model is not vmap-able


def make_loss(cfg, actor):
    from trainers.ppo_loss import ExpertPPOLoss, value_from_actor_output

    return ExpertPPOLoss(
        actor,
        value_from_actor_output(),  # the actor's model writes state_value in the same pass
        clip_epsilon=float(cfg.loss.clip_epsilon),
        entropy_coeff=float(cfg.loss.entropy_coeff),
        critic_coeff=float(cfg.loss.critic_coeff),
        loss_critic_type=str(cfg.loss.loss_critic_type),
        normalize_advantage=bool(cfg.loss.normalize_advantage),
        switch_coeff=float(cfg.loss.switch_coeff),
        kl_bc_coeff=float(cfg.loss.kl_bc_coeff),
    )


def make_optimizer(cfg, actor_params, critic_params) -> torch.optim.Optimizer:
    """Adam with two groups, "actor" (trunk + policy head) and "critic" (value head), each with its
    own base LR (stored as `base_lr`, scaled by the warm-up / ramp / anneal schedule)."""
    groups = [
        {"params": list(actor_params), "lr": float(cfg.optim.actor_lr), "base_lr": float(cfg.optim.actor_lr), "name": "actor"},
        {"params": list(critic_params), "lr": float(cfg.optim.critic_lr), "base_lr": float(cfg.optim.critic_lr), "name": "critic"},
    ]
    return torch.optim.Adam(groups, eps=float(cfg.optim.eps), weight_decay=float(cfg.optim.weight_decay))


# --------------------------------------------------------------------------------------------
# Schedules (pure functions of the frame counter, so a resumed run follows the same curve)


def actor_lr_scale(frames: int, warmup_frames: int, ramp_frames: int) -> float:
    """0 during the critic warm-up, then a linear ramp to 1 over `ramp_frames` (PIRLNav)."""
    if frames < warmup_frames:
        return 0.0
    if ramp_frames <= 0:
        return 1.0
    return min(1.0, (frames - warmup_frames + 1) / ramp_frames)


def anneal_scale(frames: int, total_frames: int, enabled: bool) -> float:
    return max(0.0, 1.0 - frames / total_frames) if enabled else 1.0


def kl_bc_coeff_at(frames: int, coeff: float, warmup_frames: int, decay_frames: int) -> float:
    """Full weight through the warm-up, then a linear decay to 0 over `decay_frames` (0: constant)."""
    if decay_frames <= 0 or frames < warmup_frames:
        return float(coeff)
    return float(coeff) * max(0.0, 1.0 - (frames - warmup_frames) / decay_frames)


# --------------------------------------------------------------------------------------------
# Diagnostics


def episode_stats(data) -> dict[str, float]:
    """Episodes that ended in this batch: return (shaped and env), length, collision rate; and the
    per-step env reward / collision penalty sums of the batch."""
    nxt = data.get("next")
    done = nxt.get("done").reshape(-1)
    out: dict[str, float] = {
        "train/env_reward_per_step": float(nxt.get("env_reward").float().mean()),
        "train/collision_penalty_per_step": float(nxt.get("collision_penalty").float().mean()),
        "train/reward_per_step": float(nxt.get("reward").float().mean()),
    }
    crashed_step = nxt.get("collision_penalty").reshape(-1) < 0
    out["train/crashes"] = float(crashed_step.sum())
    n = int(done.sum())
    out["train/episodes"] = float(n)
    if n:
        out["train/episode_reward"] = float(nxt.get("episode_reward").reshape(-1)[done].mean())
        if "step_count" in nxt.keys():
            out["train/episode_length"] = float(nxt.get("step_count").reshape(-1)[done].float().mean())
        out["train/collision_rate"] = float(nxt.get("crashed").reshape(-1)[done].float().mean())
        # The penalty is paid once, on the crash step, which ends the episode: the unshaped episode
        # return is the shaped one minus the final step's penalty.
        out["train/episode_env_reward"] = out["train/episode_reward"] - float(
            nxt.get("collision_penalty").reshape(-1)[done].mean())
    return out

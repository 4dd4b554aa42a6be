"""The training envs of a PPO run: one constructor per collector worker (SerialEnv of n slots)."""

from __future__ import annotations

import functools
from typing import Any, Callable, Sequence

from omegaconf import DictConfig, OmegaConf
from torchrl.envs import SerialEnv

from envs.make import env_factory as default_env_factory
from envs.observation import ObservationConfig
from trainers.common.threads import keeping_thread_count

__all__ = ["scenario_list", "env_overrides", "make_env_fns", "make_probe_env_fn", "serial_env", "ThreadKeepingSerialEnv"]


class ThreadKeepingSerialEnv(SerialEnv):
    """A SerialEnv whose close() leaves torch's thread count as it found it: the in-process
    Collector closes its env itself once its frames are done, so without this a 1-worker PPO run
    left its process on all cores' worth of intra-op threads."""

    def close(self, *args, **kwargs):
        with keeping_thread_count():
            return super().close(*args, **kwargs)


def scenario_list(cfg) -> list[str]:
    scenarios = cfg.env.scenarios
    return [scenarios] if isinstance(scenarios, str) else list(scenarios)


def env_overrides(cfg) -> dict[str, Any]:
    """`env.overrides` as a plain dict (highway-env config keys applied to every training scenario)."""
    overrides = cfg.env.overrides
    return OmegaConf.to_container(overrides, resolve=True) if isinstance(overrides, DictConfig) else dict(overrides or {})


def _env_slot_fns(cfg, env_factory: Callable[..., Any] | None, obs_config=None) -> list[Callable[[], Any]]:
    """One picklable single-env constructor per env slot k = worker * envs_per_worker + j;
    slot k drives scenarios[k % len(scenarios)] with seed `seed + 1000 k`. `obs_config`: the
    observation the policy reads (envs.ObservationConfig; None or the default: not passed on)."""
    factory = default_env_factory if env_factory is None else env_factory  # one torch thread, then make_env
    scenarios = scenario_list(cfg)
    overrides = env_overrides(cfg)
    slots = int(cfg.collector.num_workers) * int(cfg.collector.envs_per_worker)
    goal_bonus = float(cfg.env.get("goal_bonus", 0.0))
    # only the arguments a run uses, so a factory without them still works
    extra: dict[str, Any] = {"goal_bonus": goal_bonus} if goal_bonus > 0 else {}
    lane_shaping = float(cfg.env.get("lane_shaping", 0.0))
    if lane_shaping > 0:
        extra["lane_shaping"] = lane_shaping
    if obs_config is not None and obs_config != ObservationConfig():
        extra["obs_config"] = obs_config
    if float(cfg.loss.get("teacher_coeff", 0.0)) > 0:  # the teacher term: label every visited state
        extra.update(expert_labels=True, demonstrator=str(cfg.env.get("teacher", "rule")))
    return [
        functools.partial(
            factory,
            scenarios[k % len(scenarios)],
            seed=int(cfg.seed) + 1000 * k,
            collision_penalty=float(cfg.env.collision_penalty),
            overrides=overrides,
            **extra,
        )
        for k in range(slots)
    ]


def serial_env(fns: Sequence[Callable[[], Any]]):
    """The envs of one collector worker, stepped one after the other in that worker's process
    (torchrl SerialEnv, batch [n]): the worker's policy runs once per step on all n of them, so its
    fixed per-call cost is shared by n frames."""
    return ThreadKeepingSerialEnv(len(fns), list(fns))


def make_env_fns(cfg, env_factory: Callable[..., Any] | None = None, obs_config=None) -> list[Callable[[], Any]]:
    """One picklable env constructor per collector worker. With `collector.envs_per_worker` n > 1,
    a worker's env is a SerialEnv of n slots (batch [n]); with n = 1 it is the single env itself."""
    slots = _env_slot_fns(cfg, env_factory, obs_config)
    n = int(cfg.collector.envs_per_worker)
    if n == 1:
        return slots
    return [functools.partial(serial_env, slots[w * n : (w + 1) * n]) for w in range(len(slots) // n)]


def make_probe_env_fn(cfg, env_factory: Callable[..., Any] | None = None, obs_config=None) -> Callable[[], Any]:
    """A single (unbatched) env of slot 0: the specs the policy is built from."""
    return _env_slot_fns(cfg, env_factory, obs_config)[0]

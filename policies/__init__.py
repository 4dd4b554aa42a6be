"""TensorDict policies over Expert-ADS / DenseADS: actor (ProbabilisticActor, masked categorical), critic.

    actor, critic = make_actor_critic(env)                      # default Expert-ADS
    actor, critic = make_actor_critic(env, {"kind": "dense"})   # DenseADS; any ModelConfig field works
    save_policy(path, actor, kind="bc", counters={...}, config={...})
    actor, critic, meta = load_policy(path, env)                # validated against the env's specs

See policies/actor_critic.py for how actor and critic share one model forward.
"""

from __future__ import annotations

import os
from typing import Any, Mapping

from torch import nn

from expertad.contract import DENSE_OUT_KEYS, EXPERT_OUT_KEYS, OBS_KEYS, ROUTING_KEYS, key_name
from policies.actor_critic import ACTOR_VALUE_KEY, ModelCore, check_obs_shapes, make_actor_critic_from_shapes, obs_shapes_from_spec
from policies.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from policies.models import build_model, model_config, obs_shapes_of_config

__all__ = [
    "ACTOR_VALUE_KEY",
    "OBS_KEYS",
    "EXPERT_OUT_KEYS",
    "DENSE_OUT_KEYS",
    "ROUTING_KEYS",
    "make_actor_critic",
    "make_actor_critic_from_config",
    "core_of",
    "model_of",
    "policy_meta",
    "save_policy",
    "load_policy",
    "policy_from_checkpoint",
    "build_model",
    "model_config",
    "obs_shapes_of_config",
    "obs_shapes_from_spec",
    "CheckpointError",
]


def make_actor_critic_from_config(model_cfg: Mapping[str, Any] | None, obs_shapes: Mapping, action_spec=None):
    """(actor, critic) from a model config and per-sample observation shapes (no env needed)."""
    config = model_config(model_cfg, obs_shapes)
    model = build_model(config.to_dict())
    actor, critic = make_actor_critic_from_shapes(model, config.kind, obs_shapes_of_config(config), action_spec)
    core_of(actor).model_config = config
    return actor, critic


def make_actor_critic(env, model_cfg: Mapping[str, Any] | None = None):
    """`(actor, critic)` for a TorchRL env; model_cfg None -> default Expert-ADS.

    Observation sizes come from `env.observation_spec`, the action spec from `env.action_spec`.
    """
    return make_actor_critic_from_config(model_cfg, obs_shapes_from_spec(env.observation_spec), env.action_spec)


def core_of(actor) -> ModelCore:
    """The shared ModelCore inside an actor (or critic) built here."""
    for module in actor.modules():
        if isinstance(module, ModelCore):
            return module
    raise TypeError(f"{type(actor).__name__} holds no policies.ModelCore (not built by policies.make_actor_critic)")


def model_of(actor) -> nn.Module:
    """The expertad model (ExpertADS / DenseADS) behind an actor or critic."""
    return core_of(actor).model


def policy_meta(actor, *, kind: str, counters: Mapping[str, Any], config: Mapping[str, Any]) -> dict[str, Any]:
    """Checkpoint meta (docs/CONTRACTS.md) for the model behind `actor`."""
    mcfg = core_of(actor).model_config
    return {
        "kind": kind,
        "model_kind": mcfg.kind,
        "model_cfg": mcfg.to_dict(),
        "obs_spec": {key_name(k): list(v) for k, v in obs_shapes_of_config(mcfg).items()},
        "counters": dict(counters),
        "config": dict(config),
    }


def save_policy(path: str | os.PathLike, actor, *, kind: str, counters: Mapping[str, Any] | None = None,
                config: Mapping[str, Any] | None = None, extra_tensors: Mapping[str, Any] | None = None):
    """Checkpoint holding the model weights under tensors["model"] (plus `extra_tensors`)."""
    tensors = {"model": model_of(actor).state_dict(), **(extra_tensors or {})}
    return save_checkpoint(path, tensors, policy_meta(actor, kind=kind, counters=counters or {}, config=config or {}))


def load_policy(path: str | os.PathLike, env=None, *, model_kind: str | None = None):
    """Rebuild (actor, critic, meta) from a checkpoint.

    Validates the model kind (when `model_kind` is given) and, when `env` is given, the checkpoint's
    observation spec against the env's; raises policies.checkpoint.CheckpointError naming the file.
    The actor is returned in eval mode (no router noise).
    """
    tensors, meta = load_checkpoint(path, model_kind=model_kind)
    actor, critic = policy_from_checkpoint(path, tensors, meta, env)
    return actor, critic, meta


def policy_from_checkpoint(path: str | os.PathLike, tensors: Mapping[str, Any], meta: Mapping[str, Any], env=None):
    """(actor, critic) from a checkpoint already read by `load_checkpoint` (so a caller that needs its
    tensors or meta too reads the file once); the checks of `load_policy`, errors naming `path`."""
    try:
        config = model_config(meta["model_cfg"])
    except (ValueError, TypeError) as err:
        raise CheckpointError(f"{path}: invalid model_cfg ({err})") from None
    expected = obs_shapes_of_config(config)
    try:
        check_obs_shapes({k: tuple(v) for k, v in meta["obs_spec"].items()}, expected, "checkpoint obs_spec")
    except ValueError as err:
        raise CheckpointError(f"{path}: {err}") from None
    action_spec = None
    if env is not None:
        try:
            env_shapes = obs_shapes_from_spec(env.observation_spec)
            check_obs_shapes(env_shapes, expected, "env observation")
        except ValueError as err:
            raise CheckpointError(f"{path}: checkpoint model does not fit this env: {err}") from None
        action_spec = env.action_spec
    if "model" not in tensors:
        raise CheckpointError(f"{path}: wrong schema, no model weights (tensors['model'])")
    actor, critic = make_actor_critic_from_config(config.to_dict(), expected, action_spec)
    try:
        model_of(actor).load_state_dict(tensors["model"])
    except RuntimeError as err:
        first = " ".join(str(err).split())[:200]
        raise CheckpointError(f"{path}: weights do not match model_cfg ({first})") from None
    actor.eval()
    return actor, critic

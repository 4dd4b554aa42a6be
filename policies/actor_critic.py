"""TensorDict actor and critic over one shared Expert-ADS / DenseADS model.

Design (why it looks like this):

- The model (expertad) computes everything in one forward: masked `logits`, `waypoints`,
  `state_value` and, for Expert-ADS, the routing outputs. `ModelCore` is a thin tensor-level shell
  that flattens any leading batch dims (a single env gives batch [], a collector [N], a replay
  batch [B, T]), runs the model once and returns every output.
- The **actor** is a `ProbabilisticActor` whose inner `TensorDictModule` writes *all* those outputs,
  `state_value` included, then samples `action` (categorical index) from a `MaskedCategorical`
  driven by `action_mask` and writes `action_log_prob`. So one actor call leaves the value in the
  TensorDict too: a PPO loop that runs the actor on a batch already has `state_value` with its
  graph, and can use it instead of calling the critic (one trunk pass per update).
- The **critic** is a `ValueOperator` over the *same* `ModelCore` (shared parameters, not a copy)
  that writes only `state_value`; it exists for code that wants a standalone value function
  (torchrl's GAE / ClipPPOLoss call it separately, which costs a second trunk pass).

Both are plain picklable modules, so they work inside `Collector` and `MultiSyncCollector`.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.modules import MaskedCategorical, ProbabilisticActor, ValueOperator

from expertad.contract import DENSE_OUT_KEYS, EXPERT_OUT_KEYS, OBS_KEYS, ROUTING_KEYS, key_name

__all__ = [
    "ModelCore",
    "obs_shapes_from_spec",
    "check_obs_shapes",
    "make_actor_critic_from_shapes",
]

def obs_shapes_from_spec(observation_spec) -> dict:
    """Per-sample shape of every model input in an env's observation_spec (batch dims stripped)."""
    shapes = {}
    batch_ndim = len(observation_spec.shape)
    missing = []
    for key in OBS_KEYS:
        try:
            spec = observation_spec[key]
        except KeyError:
            missing.append(key_name(key))
            continue
        shapes[key] = tuple(spec.shape[batch_ndim:])
    if missing:
        raise ValueError(f"the env's observation_spec lacks {', '.join(missing)} "
                         f"(the policy reads {', '.join(key_name(k) for k in OBS_KEYS)})")
    return shapes


def check_obs_shapes(found: Mapping, expected: Mapping, what: str = "observation") -> None:
    """Raise ValueError naming every key whose per-sample shape differs."""
    bad = []
    for key in OBS_KEYS:
        f = found.get(key, found.get(key_name(key)))
        e = expected.get(key, expected.get(key_name(key)))
        if f is None or e is None:
            bad.append(f"{key_name(key)}: {'missing' if f is None else tuple(f)} vs expected "
                       f"{'missing' if e is None else tuple(e)}")
        elif tuple(f) != tuple(e):
            bad.append(f"{key_name(key)}: {tuple(f)} vs expected {tuple(e)}")
    if bad:
        raise ValueError(f"{what} shapes do not match the model: " + "; ".join(bad))


class ModelCore(nn.Module):
    """Runs the model once on flattened observations and returns all its outputs as a tuple.

    forward(*obs) with obs in OBS_KEYS order, each shaped [*batch, *obs_shapes[key]]; returns the
    tensors of `out_keys`, each shaped [*batch, ...].
    """

    def __init__(self, model: nn.Module, obs_shapes: Mapping, out_keys: Sequence[str]):
        super().__init__()
        self.model = model
        self.obs_shapes = {key_name(k): tuple(v) for k, v in obs_shapes.items()}
        self.out_keys = tuple(out_keys)

    def forward(self, *obs: torch.Tensor):
        first = obs[0]
        batch = first.shape[: first.dim() - len(self.obs_shapes[key_name(OBS_KEYS[0])])]
        flat = {}
        for key, x in zip(OBS_KEYS, obs):
            flat[key] = x.reshape((-1,) + self.obs_shapes[key_name(key)])
        n = flat[OBS_KEYS[0]].shape[0]
        td = TensorDict({}, batch_size=[n], device=first.device)
        for key, x in flat.items():
            td.set(key, x)
        out = self.model(td)
        result = []
        for key in self.out_keys:
            value = out.get(key)
            result.append(value.reshape(tuple(batch) + tuple(value.shape[1:])))
        return tuple(result)


class _ValueOf(nn.Module):
    """Picks `state_value` out of a shared ModelCore's outputs (for the ValueOperator)."""

    def __init__(self, core: ModelCore):
        super().__init__()
        self.core = core
        self.index = core.out_keys.index("state_value")

    def forward(self, *obs: torch.Tensor) -> torch.Tensor:
        return self.core(*obs)[self.index]


def make_actor_critic_from_shapes(
    model: nn.Module, model_kind: str, obs_shapes: Mapping, action_spec=None
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Actor and critic sharing `model` (see the module docstring)."""
    out_keys = EXPERT_OUT_KEYS if model_kind == "expert" else DENSE_OUT_KEYS
    core = ModelCore(model, obs_shapes, out_keys)
    module = TensorDictModule(core, in_keys=list(OBS_KEYS), out_keys=list(out_keys))
    actor = ProbabilisticActor(
        module,
        in_keys={"logits": "logits", "mask": "action_mask"},
        out_keys=["action"],
        spec=action_spec,
        distribution_class=MaskedCategorical,
        return_log_prob=True,
        log_prob_key="action_log_prob",
        default_interaction_type=InteractionType.DETERMINISTIC,
    )
    critic = ValueOperator(_ValueOf(core), in_keys=list(OBS_KEYS), out_keys=["state_value"])
    return actor, critic

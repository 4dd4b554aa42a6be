"""TensorDict actor and critic over one shared Expert-ADS / DenseADS model.

Design (why it looks like this):

- The model (expertad) computes everything in one forward: masked `logits`, `waypoints`,
  `state_value` and, for Expert-ADS, the routing outputs. `ModelCore` is a thin tensor-level shell
  that flattens any leading batch dims (a single env gives batch [], a collector [N], a replay
  batch [B, T]), runs the model once and returns every output.
- The **actor** is a `ProbabilisticActor` of three modules: `actor[0]`, a `TensorDictModule` that
  writes *all* those outputs under their contract names (expertad/contract.py, `state_value`
  included: BC and open-loop validation call `actor[0]` for the model outputs); `actor[1]`, which
  files the value under `ACTOR_VALUE_KEY` ("actor_state_value"); then the distribution module,
  which samples `action` (categorical index) from a `MaskedCategorical` driven by `action_mask` and
  writes `action_log_prob`. So one actor call leaves the value in the TensorDict too, with its
  graph: the project's PPO loss reads it instead of calling the critic (one trunk pass per update,
  trainers/objectives/ppo.py `value_from_actor_output`).
- The actor never leaves `state_value` at the root. That key belongs to the **critic**, a
  `ValueOperator` over the *same* `ModelCore` (shared parameters, not a copy) that writes only
  `state_value`. Stock TorchRL components rely on it: `GAE(value_network=critic)` selects
  `state_value` at the root and in `next` and stacks the two, which fails if only the root has it
  (tests/test_torchrl_interop.py runs the stock recipe). The critic costs a second trunk pass.

Both are plain picklable modules, so they work inside `Collector` and `MultiSyncCollector`.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import InteractionType, TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.data import Composite
from torchrl.modules import (MaskedCategorical, ProbabilisticActor, SafeProbabilisticModule,
                             SafeProbabilisticTensorDictSequential, ValueOperator)

from expertad.contract import DENSE_OUT_KEYS, EXPERT_OUT_KEYS, OBS_KEYS, key_name

__all__ = [
    "ACTOR_VALUE_KEY",
    "ModelCore",
    "obs_shapes_from_spec",
    "check_obs_shapes",
    "make_actor_critic_from_shapes",
]

# Where the actor files the value of its one model pass (never `state_value`: see the module docstring).
ACTOR_VALUE_KEY = "actor_state_value"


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


class _FileValue(TensorDictModuleBase):
    """Moves the model's `state_value` to ACTOR_VALUE_KEY inside the actor (actor[1])."""

    def __init__(self, source: str = "state_value", target: str = ACTOR_VALUE_KEY):
        super().__init__()
        self.in_keys, self.out_keys = [source], [target]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], tensordict.pop(self.in_keys[0]))
        return tensordict


class ExpertActor(ProbabilisticActor):
    """A ProbabilisticActor (masked categorical over the 5 actions) with the model module first
    (actor[0], every model output), `_FileValue` second, the distribution module last."""

    def __init__(self, module: TensorDictModule, action_spec=None):
        spec = Composite(action=action_spec) if action_spec is not None else None
        dist = SafeProbabilisticModule(
            in_keys={"logits": "logits", "mask": "action_mask"},
            out_keys=["action"],
            spec=spec,
            distribution_class=MaskedCategorical,
            return_log_prob=True,
            log_prob_key="action_log_prob",
            default_interaction_type=InteractionType.DETERMINISTIC,
        )
        # ProbabilisticActor.__init__ takes exactly (module, distribution); the sequence it builds
        # takes any modules before the distribution.
        SafeProbabilisticTensorDictSequential.__init__(self, module, _FileValue(), dist)
        self._out_keys_apparent = [k for k in self._out_keys if k != "state_value"]  # what the actor leaves


def make_actor_critic_from_shapes(
    model: nn.Module, model_kind: str, obs_shapes: Mapping, action_spec=None
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Actor and critic sharing `model` (see the module docstring)."""
    out_keys = EXPERT_OUT_KEYS if model_kind == "expert" else DENSE_OUT_KEYS
    core = ModelCore(model, obs_shapes, out_keys)
    module = TensorDictModule(core, in_keys=list(OBS_KEYS), out_keys=list(out_keys))
    actor = ExpertActor(module, action_spec)
    critic = ValueOperator(_ValueOf(core), in_keys=list(OBS_KEYS), out_keys=["state_value"])
    return actor, critic

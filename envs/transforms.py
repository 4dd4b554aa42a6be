"""TorchRL transforms of the driving envs: the collision penalty, and the standard transform stack."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, InitTracker, RewardSum, StepCounter, Transform

ENV_REWARD_KEY = "env_reward"
COLLISION_PENALTY_KEY = "collision_penalty"
CRASHED_KEY = "crashed"


class CollisionPenalty(Transform):
    """reward <- env reward - coef on the step where the ego crashes (crashed goes False -> True), else unchanged.

    Writes the unshaped env reward to `env_reward` [1] and the added term to `collision_penalty` [1] (both
    under "next" at every step, zeros at reset). coef is in reward units (highway-env rewards are ~[0, 1]
    per step), coef = 0 disables the shaping but keeps the keys.
    """

    def __init__(self, coef: float = 1.0, reward_key: str = "reward", crashed_key: str = CRASHED_KEY) -> None:
        if not coef >= 0:
            raise ValueError(f"collision penalty coefficient must be >= 0, got {coef!r}")
        super().__init__(in_keys=[reward_key], out_keys=[reward_key])
        self.coef = float(coef)
        self.reward_key = reward_key
        self.crashed_key = crashed_key

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get(self.reward_key)
        crashed_now = next_tensordict.get(self.crashed_key).reshape(reward.shape)
        crashed_before = tensordict.get(self.crashed_key, None)
        if crashed_before is None:
            crashed_before = torch.zeros_like(crashed_now)
        new_crash = crashed_now & ~crashed_before.reshape(reward.shape)
        penalty = -self.coef * new_crash.to(reward.dtype)
        next_tensordict.set(ENV_REWARD_KEY, reward.clone())
        next_tensordict.set(COLLISION_PENALTY_KEY, penalty)
        next_tensordict.set(self.reward_key, reward + penalty)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        zeros = torch.zeros((*tensordict_reset.batch_size, 1), dtype=torch.float32, device=tensordict_reset.device)
        tensordict_reset.set(ENV_REWARD_KEY, zeros)
        tensordict_reset.set(COLLISION_PENALTY_KEY, zeros.clone())
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = (*observation_spec.shape, 1)
        observation_spec[ENV_REWARD_KEY] = Unbounded(shape, dtype=torch.float32, device=observation_spec.device)
        observation_spec[COLLISION_PENALTY_KEY] = Unbounded(shape, dtype=torch.float32, device=observation_spec.device)
        return observation_spec


def make_transforms(collision_penalty: float = 1.0) -> Compose:
    """InitTracker, StepCounter, CollisionPenalty(collision_penalty), RewardSum (episode sum of the shaped reward)."""
    return Compose(InitTracker(), StepCounter(), CollisionPenalty(collision_penalty), RewardSum())

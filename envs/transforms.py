"""TorchRL transforms of the driving envs: the collision penalty, the goal bonus, the lane shaping, and the
standard transform stack."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, InitTracker, RewardSum, StepCounter, Transform

ENV_REWARD_KEY = "env_reward"
COLLISION_PENALTY_KEY = "collision_penalty"
GOAL_BONUS_KEY = "goal_bonus"
LANE_SHAPING_KEY = "lane_shaping"
LANES_TO_GOAL_KEY = "lanes_to_goal"
CRASHED_KEY = "crashed"
ARRIVED_KEY = "arrived"


def became_true(tensordict: TensorDictBase, next_tensordict: TensorDictBase, key: str, shape) -> torch.Tensor:
    """The boolean fact `key` is True after this step and was not before it (False at the root
    counts as before; a root without the key, e.g. a fresh reset, as False). Reshaped to `shape`."""
    now = next_tensordict.get(key).reshape(shape)
    before = tensordict.get(key, None)
    return now if before is None else now & ~before.reshape(shape)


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
        penalty = -self.coef * became_true(tensordict, next_tensordict, self.crashed_key, reward.shape).to(reward.dtype)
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


class _RewardTerm(Transform):
    """A term added to the reward at every step and filed under its own key `term_key` [1] (under
    "next" at every step, zeros at reset). Subclasses define `term(root, next, reward) -> [*batch, 1]`."""

    term_key: str
    term_name: str  # in error messages

    def __init__(self, coef: float, reward_key: str = "reward") -> None:
        if not coef > 0:
            raise ValueError(f"{self.term_name} coefficient must be > 0 (leave the transform out for none), got {coef!r}")
        super().__init__(in_keys=[reward_key], out_keys=[reward_key])
        self.coef = float(coef)
        self.reward_key = reward_key

    def term(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase, reward: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get(self.reward_key)
        term = self.term(tensordict, next_tensordict, reward).to(reward.dtype)
        next_tensordict.set(self.term_key, term)
        next_tensordict.set(self.reward_key, reward + term)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset.set(self.term_key, torch.zeros((*tensordict_reset.batch_size, 1), dtype=torch.float32,
                                                        device=tensordict_reset.device))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.term_key] = Unbounded((*observation_spec.shape, 1), dtype=torch.float32,
                                                    device=observation_spec.device)
        return observation_spec


class GoalBonus(_RewardTerm):
    """reward <- reward + coef on the first step of an episode where the ego has reached its goal
    (the `arrived` fact goes False -> True: the roundabout exit, the intersection's destination, the
    exit lane, the merge point passed, or a whole episode survived for the duration scenarios).

    Why: highway-env's own rewards do not pay for arriving. roundabout-v0 maps the step reward
    -1 * crash + 0.2 * high speed - 0.05 * lane change onto [0, 1], so a car that stands still earns
    0.83 per step and one at top speed 1.0; arrival earns nothing, and the episode goes on after it.
    With a collision penalty, PPO then learns to creep (measured: 2 % collisions, 6 % success in the
    roundabout, results/all_scenarios_teacher/). The bonus makes arriving worth more than waiting.
    Writes the added term to `goal_bonus` [1] (under "next" at every step, zeros at reset).
    """

    term_key, term_name = GOAL_BONUS_KEY, "goal bonus"

    def __init__(self, coef: float, reward_key: str = "reward", arrived_key: str = ARRIVED_KEY) -> None:
        super().__init__(coef, reward_key)
        self.arrived_key = arrived_key

    def term(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase, reward: torch.Tensor) -> torch.Tensor:
        return self.coef * became_true(tensordict, next_tensordict, self.arrived_key, reward.shape).to(reward.dtype)


class LaneShaping(_RewardTerm):
    """reward <- reward + coef * (lanes_to_goal before the step - lanes_to_goal after it).

    `lanes_to_goal` [1] is the env fact "lane changes the ego still needs toward its goal lane"
    (envs/scenario_wrapper.py ScenarioWrapper: the exit lane in exit, 0 in every other scenario, so there the
    term is 0). Each lane change toward the exit earns coef, each one away from it costs coef.

    Why: in exit, the goal bonus pays only once the ego is in the exit lane, up to six lane changes
    from where it starts; with sampled actions PPO never got there (0 of 40 episodes,
    results/all_scenarios_teacher/analysis/exploration.md), so the bonus was never seen. This is the
    difference of the potential Phi(s) = -coef * lanes_to_goal(s) (potential-based shaping, Ng, Harada
    and Russell 1999, "Policy invariance under reward transformations", ICML), undiscounted: over an
    episode it sums to coef * (lane changes at the start - lane changes left at the end), so it
    cannot be farmed by changing lanes back and forth. Writes the added term to `lane_shaping` [1]
    (under "next" at every step, zeros at reset).
    """

    term_key, term_name = LANE_SHAPING_KEY, "lane shaping"

    def __init__(self, coef: float, reward_key: str = "reward", lanes_key: str = LANES_TO_GOAL_KEY) -> None:
        super().__init__(coef, reward_key)
        self.lanes_key = lanes_key

    def term(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase, reward: torch.Tensor) -> torch.Tensor:
        after = next_tensordict.get(self.lanes_key).reshape(reward.shape)
        before = tensordict.get(self.lanes_key, None)
        if before is None:  # a root without the fact: nothing to compare with
            return torch.zeros_like(after)
        return self.coef * (before.reshape(reward.shape) - after)


def make_transforms(collision_penalty: float = 1.0, goal_bonus: float = 0.0, lane_shaping: float = 0.0) -> Compose:
    """InitTracker, StepCounter, CollisionPenalty(collision_penalty), GoalBonus(goal_bonus) when
    goal_bonus > 0 and LaneShaping(lane_shaping) when lane_shaping > 0 (without them the env's keys are
    as before), RewardSum (episode sum of the shaped reward)."""
    if not goal_bonus >= 0:
        raise ValueError(f"goal bonus must be >= 0, got {goal_bonus!r}")
    if not lane_shaping >= 0:
        raise ValueError(f"lane shaping must be >= 0, got {lane_shaping!r}")
    shaping = [CollisionPenalty(collision_penalty)] + ([GoalBonus(goal_bonus)] if goal_bonus > 0 else []) \
        + ([LaneShaping(lane_shaping)] if lane_shaping > 0 else [])
    return Compose(InitTracker(), StepCounter(), *shaping, RewardSum())

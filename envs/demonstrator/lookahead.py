"""`LookaheadDemonstrator`: privileged search over action sequences on deep copies of the simulator."""

from __future__ import annotations

import itertools
import math
from typing import Any

from envs.demonstrator.prediction import fork_simulator
from envs.demonstrator.rule import RuleDemonstrator, nothing_to_decide
from envs.scenarios import get_scenario
from expertad.contract import Action


class LookaheadDemonstrator:
    """Privileged search over action sequences on deep copies of the simulator."""

    kind = "lookahead"

    def __init__(self, scenario_name: str, seed: int | None = None, depth: int = 2, rollout: int = 2):
        self.scenario = get_scenario(scenario_name)
        self.rule = RuleDemonstrator(scenario_name, seed=seed)
        self.depth = depth
        self.rollout = rollout
        self.seed = seed

    def reset(self) -> None:
        self.rule.reset()

    def _simulate(self, env: Any, plan: list[int]) -> tuple[float, bool]:
        sim = fork_simulator(env, self.seed)
        total, gamma = 0.0, 1.0
        # the planned actions (an unavailable one held as IDLE), then the rule driver for `rollout` steps
        for step in range(len(plan) + self.rollout):
            if step < len(plan):
                a = plan[step] if plan[step] in sim.action_type.get_available_actions() else Action.IDLE
            else:
                a = self.rule.act(sim)
            sim.time += 1 / sim.config["policy_frequency"]
            sim._simulate(a)
            total += gamma * float(sim._reward(a))
            gamma *= 0.9
            if sim.vehicle.crashed:
                return total, True
        return total, False

    def act(self, env_unwrapped: Any) -> int:
        env = env_unwrapped
        if (trivial := nothing_to_decide(env)) is not None:
            return trivial
        avail = list(env.action_type.get_available_actions())
        default = self.rule.act(env)
        best_key, best_action = None, default
        for first in avail:
            value = -math.inf
            for rest in itertools.product([Action.IDLE, Action.SLOWER, Action.FASTER], repeat=self.depth - 1):
                total, crashed = self._simulate(env, [first, *rest])
                score = total - (100.0 if crashed else 0.0)
                value = max(value, score)
            key = (value, first == default)
            if best_key is None or key > best_key:
                best_key, best_action = key, first
        return best_action

"""`SearchDemonstrator`: the rule driver, overruled by a privileged beam search where it falls short.

The search plans on copies of the simulator itself, so the other vehicles react to the ego exactly as
they will (highway-env's IDM / MOBIL traffic is deterministic once spawned). What the copies do not
know: vehicles that enter later (the copies are stepped as `AbstractEnv._simulate`, without
intersection-v0's spawning), and random route choices at a branch, which each copy draws from its own
fixed-seed generator, never from the simulator's (labelling a state never changes the episode).

For every available first action, a beam of `SearchParams.beam` plans is grown `depth` decisions deep
over every available action. A plan is worth the distance the ego drives along its road (its progress:
speed integrated over time), plus `goal_bonus` once the scenario's goal is reached, minus
`lane_cost` metres per lane change still needed to reach the exit at its end and `lane_urgency` metres per
lane change still needed after each of its decisions (exit). A plan whose simulated ego
crashes is worth `CRASH_VALUE` plus 10 per second it lasted (a later crash is the lesser evil); a plan
from whose end neither holding nor braking for `fallback` more decisions avoids a crash loses
`DEAD_END_COST` (it drives into a trap the horizon does not show), and a dead end is kept in the beam
only where no other plan is left (`_select`). The first action of the best plan
is taken, unless the rule driver's action is within `tolerance` of it: then the rule driver's (its
style, keep-right and gap choice, is kept wherever the search does not find it clearly worse).

The rule driver's action is searched first; when its best plan is within `tolerance` of `value_bound`
(no plan from this state can be worth more), the others are not searched: the decision is the same,
and with highway-dense's 1000 m tolerance most decisions cost one first action's plans instead of five.

Cost: 40-120 one-decision simulator copies per decision, with their fallbacks; docs/demonstrator.md has the
measured cost per scenario (a median of 1.0-1.8 s per decision on a shared 2-core machine).
"""

from __future__ import annotations

import math
from typing import Any

from envs.demonstrator.params import SearchParams, scenario_search_params
from envs.demonstrator.prediction import fork_simulator
from envs.demonstrator.rule import RuleDemonstrator, nothing_to_decide
from envs.scenarios import get_scenario
from envs.simulator import in_exit_lane, lanes_to_exit
from expertad.contract import Action

CRASH_VALUE = -1.0e4  # plan value of a crash at t = 0 [m-equivalent]
DEAD_END_COST = 5.0e3  # subtracted when no fallback from the plan's end avoids a crash


class _Plan:
    """A simulator copy at the end of a plan, the distance driven to get there [m] and the time of a crash."""

    __slots__ = ("sim", "progress", "crash_time", "lane_debt", "value")

    def __init__(self, sim: Any, progress: float, crash_time: float | None, lane_debt: float = 0.0) -> None:
        self.sim, self.progress, self.crash_time = sim, progress, crash_time
        self.lane_debt = lane_debt  # exit: lane changes still needed, summed over the plan's decisions
        self.value = -math.inf


class SearchDemonstrator:
    """The rule driver, overruled by a beam search on simulator copies (see the module docstring)."""

    kind = "search"

    def __init__(self, scenario_name: str, seed: int | None = None, params: SearchParams | None = None):
        self.scenario = get_scenario(scenario_name)
        self.rule = RuleDemonstrator(scenario_name, seed=seed)
        self.params = params or scenario_search_params(scenario_name)
        self.seed = seed
        self.overruled = 0  # decisions where the search took another action than the rule driver
        self.decisions = 0
        self.accepted_early = 0  # decisions kept without searching the other first actions (`act`)
        self.rule_action: int | None = None

    def reset(self) -> None:
        self.rule.reset()

    # ------------------------------------------------------------------ simulation
    def _fork(self, env: Any) -> Any:
        return fork_simulator(env, self.seed)

    @staticmethod
    def _advance(sim: Any, action: int) -> float:
        """One decision of `action` on `sim` (as AbstractEnv.step, without observation and reward);
        the distance the ego drove [m]."""
        frames = int(sim.config["simulation_frequency"] // sim.config["policy_frequency"])
        dt = 1.0 / sim.config["simulation_frequency"]
        driven = 0.0
        sim.time += 1.0 / sim.config["policy_frequency"]
        for frame in range(frames):
            if sim.steps % frames == 0:
                sim.action_type.act(action)
            sim.road.act()
            sim.road.step(dt)
            sim.steps += 1
            driven += max(float(sim.vehicle.speed), 0.0) * dt
            if sim.vehicle.crashed:
                break
        return driven

    def _child(self, plan: _Plan, action: int) -> _Plan:
        sim = self._fork(plan.sim)
        driven = self._advance(sim, action)
        crash = float(sim.time) if sim.vehicle.crashed else None
        debt = plan.lane_debt + (lanes_to_exit(sim) if self.scenario.goal_kind == "exit" else 0)
        return _Plan(sim, plan.progress + driven, crash, debt)

    # ------------------------------------------------------------------ value
    def _goal(self, sim: Any) -> bool:
        kind = self.scenario.goal_kind
        if kind == "exit":
            return in_exit_lane(sim)
        if kind == "arrival" and hasattr(sim, "has_arrived"):
            return bool(sim.has_arrived(sim.vehicle))
        return False

    def _value(self, plan: _Plan) -> float:
        p = self.params
        if plan.crash_time is not None:
            return CRASH_VALUE + 10.0 * plan.crash_time
        value = plan.progress
        if self._goal(plan.sim):
            value += p.goal_bonus
        elif self.scenario.goal_kind == "exit":
            if plan.sim.vehicle.lane_index[0] in ("2", "3"):  # drove past the exit on the highway
                value -= p.goal_bonus
            else:
                value -= p.lane_cost * lanes_to_exit(plan.sim) + p.lane_urgency * plan.lane_debt
        return value

    def _has_fallback(self, plan: _Plan) -> bool:
        """Some hold / brake continuation of `fallback` decisions from the plan's end is crash-free."""
        if self.params.fallback <= 0 or self._goal(plan.sim):
            return True
        for action in (Action.SLOWER, Action.IDLE):
            sim = self._fork(plan.sim)
            for _ in range(self.params.fallback):
                self._advance(sim, action)
                if sim.vehicle.crashed:
                    break
            else:
                return True
        return False

    # ------------------------------------------------------------------ decision
    def _select(self, plans: list[_Plan], k: int) -> list[_Plan]:
        """The `k` most valuable plans that are not dead ends (a crash-free fallback exists from their
        end); where fewer exist, the best of the rest, valued with their crash or dead-end cost."""
        for plan in plans:
            plan.value = self._value(plan)
        plans.sort(key=lambda c: c.value, reverse=True)
        kept, rest = [], []
        for plan in plans:
            if len(kept) == k:
                break
            if plan.crash_time is None and self._has_fallback(plan):
                kept.append(plan)
                continue
            if plan.crash_time is None:
                plan.value -= DEAD_END_COST
            rest.append(plan)
        if len(kept) < k:
            rest.sort(key=lambda c: c.value, reverse=True)
            kept.extend(rest[: k - len(kept)])
        return kept

    def _first_action_value(self, root: _Plan, first: int) -> float:
        """The value of the best plan found that starts with `first`."""
        p = self.params
        beam = self._select([self._child(root, first)], 1)
        for _depth in range(1, p.depth):
            children = []
            for plan in beam:
                if plan.crash_time is not None:
                    children.append(plan)  # a crash ends the plan: keep it as it is
                    continue
                for action in plan.sim.action_type.get_available_actions():
                    children.append(self._child(plan, action))
            beam = self._select(children, p.beam)
        return max(plan.value for plan in beam)

    def search(self, env: Any, first_actions: list[int] | None = None) -> dict[int, float]:
        """The value of the best plan found for each of `first_actions` (default: every available action).
        Every copy draws from its own fixed-seed generator, so a value does not depend on which others
        were searched, or in which order."""
        root = _Plan(env, 0.0, None)
        if first_actions is None:
            first_actions = env.action_type.get_available_actions()
        return {int(first): self._first_action_value(root, first) for first in first_actions}

    def value_bound(self, env: Any) -> float:
        """An upper bound of every plan's value from `env`'s state [m-equivalent]: twice the distance
        the ego could drive in `depth` decisions at the highest of its speed, its top set speed and
        highway-env's speed limit (the ego's speed controller only approaches its set speed, and the
        limit only brakes), plus the goal bonus."""
        ego = env.vehicle
        top_speed = max(float(ego.speed), float(type(ego).MAX_SPEED), float(max(getattr(ego, "target_speeds", [0.0]))))
        seconds = self.params.depth / float(env.config["policy_frequency"])
        return 2.0 * top_speed * seconds + max(self.params.goal_bonus, 0.0)

    def decide(self, default: int, values: dict[int, float]) -> tuple[int, bool]:
        """The full search's decision from the values of the first actions searched: the rule driver's
        action `default` when its best plan is within `tolerance` of the best one, else the first action
        of the best plan; and whether that overrules the rule driver."""
        if values.get(default, -math.inf) >= max(values.values()) - self.params.tolerance:
            return default, False
        return max(values, key=lambda a: values[a]), True

    def act(self, env_unwrapped: Any) -> int:
        env = env_unwrapped
        if (trivial := nothing_to_decide(env)) is not None:
            return trivial
        default = int(self.rule.act(env))
        self.rule_action = default  # the rule driver's action at the last decision (what an overrule replaced)
        self.decisions += 1
        available = [int(a) for a in env.action_type.get_available_actions()]
        values: dict[int, float] = {}
        if default in available:
            values = self.search(env, [default])
            # No plan can beat the rule driver's by more than the tolerance: the full search would keep
            # it too, so the other first actions need not be searched (with a large tolerance, as in
            # highway-dense, that is most decisions; the decision is the same either way).
            if values[default] >= self.value_bound(env) - self.params.tolerance:
                self.accepted_early += 1
                return default
        values |= self.search(env, [a for a in available if a != default])
        action, overruled = self.decide(default, values)
        self.overruled += int(overruled)
        return action

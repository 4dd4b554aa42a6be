"""The scenario registry: every driving scenario the project trains and evaluates on.

A scenario is a highway-env id plus the config that turns it into *our* task: the unified
5-action DiscreteMetaAction (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER), one decision per
second (policy_frequency = 1 Hz, so the BC waypoint horizons 1/2/3 s are steps +1/+2/+3), a
finite duration, and a goal that the metrics can check (`Scenario.goal_kind`).

Users test generalisation by overriding any highway-env config key:
`envs.make_env("highway", overrides={"lanes_count": 4})`.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from typing import Any, Literal

from expertad.contract import SKILL_GROUPS
from expertad.errors import InputError

__all__ = [
    "SCENARIOS", "SKILL_GROUPS", "scenario_definition", "POLICY_FREQUENCY", "GoalKind", "Scenario", "get_scenario", "scenarios_in_group",
]

GoalKind = Literal["duration", "arrival", "exit", "pass"]

# Policy frequency shared by every scenario [Hz]: one meta-action per second.
POLICY_FREQUENCY = 1


@dataclass(frozen=True)
class Scenario:
    """One registered scenario.

    name:        registry key (`make_env(name)`).
    env_id:      the highway-env gymnasium id it is built on.
    config:      highway-env config applied on top of the id's defaults.
    skill:       skill group (one of SKILL_GROUPS), for per-group metrics (paper Table 2).
    goal:        what success means, in words.
    goal_kind:   what the episode facts `arrived` / `route_progress` (envs/scenario_wrapper.py) measure:
                 "duration": survive the whole episode (`arrived` once truncated at `duration` without a
                     crash; progress = time / duration);
                 "arrival": reach the destination of the ego's planned route (progress along the route);
                 "exit": leave the highway by the exit lane (progress along x to the exit ramp, < 1 until
                     the exit lane is taken);
                 "pass": drive past the world x `extra["goal_x"]` m (merge-v0 ends the episode there)
                     without crashing (progress along x from the start to that point, < 1 until passed).
                 Every scenario is truncated at `env.time >= config["duration"]` by the wrapper.
    lane_changes: False where lateral meta-actions are never available (masked).
    lead_brake:  emergency-brake variant: a vehicle ahead of the ego brakes hard at a random moment.
    """

    name: str
    env_id: str
    config: dict[str, Any]
    skill: str
    goal: str
    goal_kind: GoalKind
    lane_changes: bool = True
    lead_brake: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def full_config(self) -> dict[str, Any]:
        """A fresh copy of the config (callers may mutate it)."""
        return copy.deepcopy(self.config)


def _config(target_speeds: list[float] | None = None, **keys: Any) -> dict[str, Any]:
    """The unified 5-action DiscreteMetaAction (with these set speeds [m/s], else highway-env's), one decision
    per second, then `keys` (highway-env config keys, in this order)."""
    action: dict[str, Any] = {"type": "DiscreteMetaAction", "longitudinal": True, "lateral": True}
    if target_speeds is not None:
        action["target_speeds"] = target_speeds  # [m/s]
    return {"action": action, "policy_frequency": POLICY_FREQUENCY, **keys}


SCENARIOS: dict[str, Scenario] = {scenario.name: scenario for scenario in (
    Scenario("highway", "highway-fast-v0", _config(duration=30), skill="overtake", goal_kind="duration",
             goal="drive 30 s in traffic without crashing, fast and keeping right"),
    # Set speeds down to 10 m/s: dense traffic jams below highway-env's lowest default set speed of 20 m/s
    # (nearby traffic at 18.6 m/s median, 15.7 at the 10th percentile), so with [20, 25, 30] the ego could only
    # weave or crash: the teacher collided in 100 % of 20 episodes on 2 lanes and 30 % on 3 (seeds 3000..;
    # results/teacher/robust_hd). Evenly spaced (envs.make.check_target_speeds); until 2026-12-21 [20, 25, 30].
    Scenario("highway-dense", "highway-fast-v0",
             _config([10, 15, 20, 25, 30], duration=30, lanes_count=4, vehicles_count=30, vehicles_density=1.5),
             skill="overtake", goal_kind="duration", goal="drive 30 s in dense 4-lane traffic without crashing"),
    # merge-v0 terminates the episode once the ego is past x = 370 m (the end of the merge section)
    Scenario("merge", "merge-v0", _config(simulation_frequency=5, duration=20), skill="merge", goal_kind="pass",
             goal="let the merging vehicles in and pass the merge section without crashing", extra={"goal_x": 370.0}),
    Scenario("roundabout", "roundabout-v0", _config([0, 8, 16], duration=11), skill="give_way",
             goal_kind="arrival", goal="enter the roundabout giving way, and leave it at the assigned exit"),
    Scenario("intersection", "intersection-v0", _config([0, 4.5, 9], duration=13, destination="o1"),
             skill="give_way", goal_kind="arrival", lane_changes=False,
             goal="cross the unsignalised intersection to the destination, yielding to traffic"),
    Scenario("exit", "exit-v0", _config([18, 24, 30], duration=18), skill="navigation", goal_kind="exit",
             goal="reach the exit lane and leave the highway through the exit"),
    # Set speeds down to 10 m/s: the other vehicles keep to the lanes' 20 m/s limit (and brake below it in
    # platoons), so with the default lowest set speed of 20 m/s the ego could never follow and wait for a gap.
    Scenario("two-way", "two-way-v0", _config([10, 15, 20, 25, 30], simulation_frequency=5, duration=20),
             skill="overtake", goal_kind="duration",
             goal="overtake slower traffic using the oncoming lane without a head-on crash"),
    # Set speeds down to 0 m/s: with highway-env's default 20/25/30 the ego can never slow below 20 m/s, so it
    # cannot stop behind a lead that brakes to a standstill and crashes whenever the next lane is occupied.
    # Evenly spaced (envs.make.check_target_speeds): until 2026-12-20 they were [0, 10, 20, 25, 30], with
    # which highway-env's SLOWER from 20 m/s kept 20 and FASTER jumped to 30 (docs/demonstrator.md).
    Scenario("emergency-brake", "highway-fast-v0", _config([0, 7.5, 15, 22.5, 30], duration=20, vehicles_count=15),
             skill="emergency_brake", goal_kind="duration", lead_brake=True,
             goal="survive a hard brake of the vehicle ahead, at a random moment, without crashing"),
)}


def scenario_definition(name: str) -> dict[str, Any]:
    """What a dataset manifest or an evaluation records of a scenario, to tell later whether the
    registry still defines it so: its highway-env id and config, as JSON types."""
    scenario = get_scenario(name)
    return json.loads(json.dumps({"env_id": scenario.env_id, "config": scenario.full_config()}))


def get_scenario(name: str) -> Scenario:
    """The registered scenario `name`, or an InputError that lists the valid names."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise InputError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}") from None


def scenarios_in_group(skill: str) -> list[str]:
    """The names of the scenarios of skill group `skill` (one of SKILL_GROUPS), in registry order."""
    if skill not in SKILL_GROUPS:
        raise InputError(f"unknown skill group {skill!r}; valid groups: {', '.join(SKILL_GROUPS)}")
    return [name for name, sc in SCENARIOS.items() if sc.skill == skill]

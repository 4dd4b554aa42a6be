"""make_env over every registered scenario: specs, determinism, ranges, action mask, penalty, errors."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch
from highway_env.vehicle.kinematics import Vehicle
from torchrl.envs.utils import check_env_specs, step_mdp

from envs import SCENARIOS, get_scenario, make_env
from envs.demonstrator_policy import DemonstratorPolicy
from envs.scenario_wrapper import EXIT_COMMAND_DISTANCE, ScenarioWrapper
from envs.simulator import unwrapped_env
from envs.observation import COMMAND_FOLLOW, COMMAND_RIGHT, ObservationConfig
from expertad import contract
from expertad.contract import Action
from expertad.errors import InputError

ALL = list(SCENARIOS)
OBS_KEYS = [key for key in contract.OBS_KEYS if key != "action_mask"]  # the float observation fields
FACT_KEYS = ["crashed", "speed", "on_road", "arrived", "route_progress", "ego_world", "agents_world", "agent_ids"]
ACTIONS = [Action.FASTER, Action.IDLE, Action.LANE_LEFT, Action.SLOWER, Action.LANE_RIGHT, Action.IDLE, Action.FASTER]


def wrapper_of(env) -> ScenarioWrapper:
    return env.base_env._env


def road_env(env):
    return wrapper_of(env).env.unwrapped


def run_actions(env, actions, td=None):
    """Step `actions` (stopping at done); returns the stacked transitions."""
    td = env.reset() if td is None else td
    out = []
    for a in actions:
        td["action"] = torch.tensor(a)
        td = env.step(td)
        out.append(td.clone())
        if td["next", "done"].item():
            break
        td = env.step_mdp(td)
    return torch.stack(out)


def test_contract_keys_and_default_shapes_are_the_observation_config_defaults():
    shapes = {**ObservationConfig().shapes, "action_mask": (contract.NUM_ACTIONS,)}
    assert shapes == contract.DEFAULT_OBS_SHAPES and set(shapes) == set(contract.OBS_KEYS)


@pytest.mark.parametrize("name", ALL)
def test_specs_and_contract_keys(name):
    env = make_env(name, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    shapes = {"bev": (4, 4, 32, 32), "agents": (8, 4, 7), "map": (6, 12, 5), "ego": (4, 6),
              ("nav", "command"): (4,), ("nav", "ref_points"): (5, 3), "action_mask": (5,),
              "crashed": (1,), "speed": (1,), "on_road": (1,), "arrived": (1,), "route_progress": (1,),
              "ego_world": (3,), "agents_world": (8, 3), "agent_ids": (8,)}
    for key, shape in shapes.items():
        assert tuple(td[key].shape) == shape, key
    assert td["action_mask"].dtype == torch.bool and td["crashed"].dtype == torch.bool
    assert td["agent_ids"].dtype == torch.int64
    step = env.rand_step(td)
    for key in ("env_reward", "collision_penalty", "reward"):
        assert step["next", key].shape == (1,)
    assert env.action_spec.n == 5


@pytest.mark.parametrize("name", ALL)
def test_seeded_rollouts_are_deterministic(name):
    def rollout(global_seed):
        random.seed(global_seed)  # python's and numpy's global RNGs must not matter
        np.random.seed(global_seed)
        torch.manual_seed(global_seed)
        env = make_env(name, seed=7)
        return run_actions(env, ACTIONS)

    a, b = rollout(1), rollout(2)
    assert a.batch_size == b.batch_size
    for key in a.keys(True, True):
        assert torch.equal(a[key], b[key]), key
    # re-seeding the same env reproduces its first observation
    env = make_env(name, seed=7)
    first = env.reset()
    env.rand_step(first)
    env.set_seed(7)
    again = env.reset()
    for key in OBS_KEYS:
        assert torch.equal(first[key], again[key]), key


@pytest.mark.parametrize("name", ALL)
def test_observations_finite_and_in_documented_ranges(name):
    env = make_env(name, seed=1)
    spec = env.observation_spec
    rollout = run_actions(env, [Action.FASTER, Action.LANE_LEFT, Action.IDLE, Action.LANE_RIGHT, Action.SLOWER, Action.IDLE])
    for td in (rollout, rollout["next"]):
        for key in OBS_KEYS:
            value = td[key]
            assert torch.isfinite(value).all(), key
            assert spec[key].is_in(value[0]), key
            assert all(spec[key].is_in(v) for v in value), key
        bev = td["bev"]
        assert set(bev[:, :, 0].unique().tolist()) <= {0.0, 1.0}
        assert set(bev[:, :, 3].unique().tolist()) <= {0.0, 1.0}
        assert (bev[:, -1, 3].sum((-1, -2)) > 0).all(), "drivable area must not be empty"
        assert ((td["route_progress"] >= 0) & (td["route_progress"] <= 1)).all()
        # absent agents are all-zero rows with id -1; present ones have their world pose
        present = td["agents"][:, :, -1, 0] > 0
        assert torch.equal(present, td["agent_ids"] >= 0)
        assert (td["agents"][~present] == 0).all()
        # map: invalid points are all zero; at least one lane point is valid
        valid = td["map"][..., 0] > 0
        assert (td["map"][~valid] == 0).all() and valid.any()
        command = td["nav", "command"]
        assert torch.equal(command.sum(-1), torch.ones(command.shape[0]))
    assert rollout["route_progress"][0].item() == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_action_mask_matches_the_road(name):
    env = make_env(name, seed=2)
    road = road_env(env)
    td = env.reset()
    for a in [Action.LANE_LEFT, Action.LANE_LEFT, Action.FASTER, Action.LANE_RIGHT, Action.LANE_RIGHT, Action.LANE_RIGHT, Action.SLOWER]:
        mask = td["action_mask"]
        ego = road.vehicle
        assert mask[Action.IDLE]
        lane_id = ego.lane_index[2]
        n_lanes = len(road.road.network.graph[ego.lane_index[0]][ego.lane_index[1]])
        if lane_id == 0:
            assert not mask[Action.LANE_LEFT]
        if lane_id == n_lanes - 1:
            assert not mask[Action.LANE_RIGHT]
        if not SCENARIOS[name].lane_changes:
            assert not mask[Action.LANE_LEFT] and not mask[Action.LANE_RIGHT]
        assert bool(mask[Action.FASTER]) == (ego.speed_index < len(ego.target_speeds) - 1)
        assert bool(mask[Action.SLOWER]) == (ego.speed_index > 0)
        # a masked action runs as IDLE: same target lane and target speed as IDLE would keep
        before = (tuple(ego.target_lane_index), ego.speed_index)
        td["action"] = torch.tensor(a)
        td = env.step(td)
        if not mask[a]:
            assert wrapper_of(env).executed_action == Action.IDLE
            assert ego.speed_index == before[1]
            assert tuple(ego.target_lane_index)[2] == before[0][2]
        if td["next", "done"].item():
            break
        td = env.step_mdp(td)


def test_intersection_never_offers_lane_changes():
    assert not SCENARIOS["intersection"].lane_changes
    rollout = make_env("intersection", seed=3).rollout(8)
    assert not rollout["action_mask"][:, [Action.LANE_LEFT, Action.LANE_RIGHT]].any()
    assert not rollout["next", "action_mask"][:, [Action.LANE_LEFT, Action.LANE_RIGHT]].any()


def _block_the_road(env, ahead: float = 12.0):
    """Put a stopped car `ahead` m in front of the ego, in its lane."""
    road = road_env(env)
    ego = road.vehicle
    s = ego.lane.local_coordinates(ego.position)[0] + ahead
    blocker = Vehicle(road.road, ego.lane.position(s, 0.0), heading=ego.lane.heading_at(s), speed=0.0)
    blocker.route = [blocker.lane_index]  # intersection-v0 deletes route-less vehicles
    road.road.vehicles.append(blocker)


@pytest.mark.parametrize("name", ALL)
def test_collision_penalty_exactly_on_the_crash_step(name):
    coef = 2.5
    env = make_env(name, seed=4, collision_penalty=coef)
    td = env.reset()
    _block_the_road(env)
    rollout = run_actions(env, [Action.FASTER] * 6, td)
    nxt = rollout["next"]
    crashed = nxt["crashed"].squeeze(-1)
    assert crashed.any(), "the blocker must be hit"
    crash_step = int(crashed.nonzero()[0])
    assert nxt["terminated"][crash_step].item()
    expected = torch.zeros(len(crashed))
    expected[crash_step] = -coef
    torch.testing.assert_close(nxt["collision_penalty"].squeeze(-1), expected)
    torch.testing.assert_close(nxt["reward"], nxt["env_reward"] + nxt["collision_penalty"])
    assert not rollout["crashed"].any()  # the step before is crash-free
    assert nxt["episode_reward"][-1].item() == pytest.approx(nxt["reward"].sum().item(), abs=1e-5)


def test_no_penalty_without_crash_and_zero_coefficient():
    env = make_env("highway", seed=5)
    rollout = run_actions(env, [Action.SLOWER, Action.IDLE, Action.IDLE])
    if not rollout["next", "crashed"].any():
        assert (rollout["next", "collision_penalty"] == 0).all()
        torch.testing.assert_close(rollout["next", "reward"], rollout["next", "env_reward"])
    env = make_env("highway", seed=4, collision_penalty=0.0)
    td = env.reset()
    _block_the_road(env)
    rollout = run_actions(env, [Action.FASTER] * 6, td)
    assert rollout["next", "crashed"].any()
    assert (rollout["next", "collision_penalty"] == 0).all()


@pytest.mark.parametrize("name", ["merge", "highway"])
def test_goal_bonus_exactly_on_the_first_arrival_step(name):
    """goal_bonus > 0 adds the bonus once, on the step `arrived` first becomes True (merge: the merge
    point passed, then arrived stays True; highway: the whole episode survived, on its last step);
    the env's keys are unchanged without it."""
    env = make_env(name, seed=3, goal_bonus=2.0, expert_labels=True)
    rollout = env.rollout(60, DemonstratorPolicy(), break_when_any_done=True)
    nxt = rollout["next"]
    arrived = nxt["arrived"].squeeze(-1)
    assert arrived.any() and not nxt["crashed"].any(), "the rule driver reaches the goal on this seed"
    first = int(arrived.nonzero()[0])
    expected = torch.zeros(len(arrived))
    expected[first] = 2.0
    torch.testing.assert_close(nxt["goal_bonus"].squeeze(-1), expected)
    torch.testing.assert_close(nxt["reward"], nxt["env_reward"] + nxt["collision_penalty"] + nxt["goal_bonus"])
    plain = make_env(name, seed=3)
    assert "goal_bonus" not in plain.reset().keys() and "goal_bonus" not in plain.observation_spec.keys()
    with pytest.raises(ValueError, match="goal bonus must be >= 0, got -1"):
        make_env(name, goal_bonus=-1.0)


def test_lane_shaping_pays_each_lane_change_toward_the_exit_once():
    """exit: lane_shaping adds coef for each lane change toward the exit lane and takes coef for each
    one away (the fact `lanes_to_goal` counts the changes still needed); other scenarios get 0, and the
    env's keys are unchanged without it."""
    env = make_env("exit", seed=0, lane_shaping=0.5)
    td = env.reset()
    start = int(td["lanes_to_goal"].item())
    assert start >= 3, "exit-v0 starts the ego several lanes left of the exit lane"
    actions = [Action.LANE_RIGHT, Action.LANE_RIGHT, Action.LANE_LEFT, Action.IDLE]
    rollout = run_actions(env, actions, td)
    nxt = rollout["next"]
    lanes = torch.cat([rollout["lanes_to_goal"][:1], nxt["lanes_to_goal"]]).squeeze(-1)
    torch.testing.assert_close(lanes, torch.tensor([start, start - 1, start - 2, start - 1, start - 1], dtype=torch.float32))
    torch.testing.assert_close(nxt["lane_shaping"].squeeze(-1), torch.tensor([0.5, 0.5, -0.5, 0.0]))
    torch.testing.assert_close(nxt["reward"], nxt["env_reward"] + nxt["collision_penalty"] + nxt["lane_shaping"])
    other = make_env("highway", seed=0, lane_shaping=0.5)
    rollout = run_actions(other, [Action.LANE_RIGHT, Action.LANE_LEFT, Action.IDLE])
    assert (rollout["next", "lane_shaping"] == 0).all() and (rollout["next", "lanes_to_goal"] == 0).all()
    plain = make_env("exit", seed=0)
    assert "lanes_to_goal" not in plain.reset().keys() and "lane_shaping" not in plain.observation_spec.keys()
    with pytest.raises(InputError, match="lane_shaping must be a number >= 0, got -1"):
        make_env("exit", lane_shaping=-1.0)


def test_lanes_to_goal_keeps_its_count_after_the_exit_is_missed():
    """Driving past the exit on the highway does not count as reaching the exit lane: the count the
    ego had before the exit stays (lanes_to_exit itself reads 0 once past it)."""
    env = make_env("exit", seed=0, lane_shaping=1.0)
    td = env.reset()
    start = td["lanes_to_goal"].item()
    rollout = run_actions(env, [Action.FASTER] * 3 + [Action.IDLE] * 15, td)
    nxt = rollout["next"]
    assert not nxt["arrived"].any()
    uw = unwrapped_env(env)
    assert uw.vehicle.lane_index[0] not in ("0", "1"), "the ego is past the exit after 18 s at top speed"
    assert (nxt["lanes_to_goal"] == start).all() and (nxt["lane_shaping"] == 0).all()


def test_unknown_scenario_lists_valid_names():
    with pytest.raises(InputError) as err:
        make_env("autobahn")
    for name in SCENARIOS:
        assert name in str(err.value)


def test_unknown_override_key_lists_valid_keys():
    with pytest.raises(InputError) as err:
        make_env("highway", overrides={"lane_count": 4})
    assert "lane_count" in str(err.value) and "lanes_count" in str(err.value) and "vehicles_density" in str(err.value)


@pytest.mark.parametrize("speeds", [[0, 10, 20, 25, 30], [20, 20, 30], [30, 25, 20], [5], "fast"])
def test_uneven_or_bad_set_speeds_are_refused(speeds):
    # highway-env maps a speed to a set-speed index as if the set speeds were evenly spaced
    with pytest.raises(InputError, match=r"target_speeds=.*\(scenario 'highway'\): expected"):
        make_env("highway", overrides={"action": {"target_speeds": speeds}})


def test_every_registered_scenario_has_even_set_speeds():
    from envs.make import check_target_speeds

    for name, scenario in SCENARIOS.items():
        speeds = scenario.config["action"].get("target_speeds")
        if speeds is not None:
            check_target_speeds(speeds, name)


def test_slower_and_faster_step_through_every_set_speed():
    """emergency-brake: from its start SLOWER brakes one set speed at a time down to 0 m/s, then FASTER
    climbs one at a time (with the uneven [0, 10, 20, 25, 30] of before, SLOWER at 20 m/s kept 20)."""
    env = make_env("emergency-brake", seed=5, overrides={"vehicles_count": 1})
    td = env.reset()
    ego = road_env(env).vehicle
    speeds = [float(v) for v in ego.target_speeds]
    seen = []
    for action in [Action.SLOWER] * 4 + [Action.FASTER] * 4:
        td["action"] = torch.tensor(int(action))
        td = step_mdp(env.step(td))
        seen.append(float(ego.target_speed))
    assert seen == [15.0, 7.5, 0.0, 0.0, 7.5, 15.0, 22.5, 30.0] and speeds == [0.0, 7.5, 15.0, 22.5, 30.0]


def test_overrides_reach_highway_env():
    env = make_env("highway", seed=0, overrides={"lanes_count": 2, "vehicles_count": 5})
    env.reset()
    road = road_env(env)
    assert road.config["lanes_count"] == 2
    assert len(road.road.network.graph["0"]["1"]) == 2


def test_obs_config_changes_shapes():
    env = make_env("roundabout", seed=0, obs_config={"agents_count": 3, "history": 2, "map_lanes": 4})
    td = env.reset()
    assert td["agents"].shape == (3, 2, 7) and td["bev"].shape == (2, 4, 32, 32)
    assert td["map"].shape == (4, 12, 5) and td["agents_world"].shape == (3, 3)
    check_env_specs(env, seed=0)


class FixedDemonstrator:
    """Stands in for envs.demonstrator: prefers SLOWER when available, else IDLE."""

    def __init__(self) -> None:
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, env_unwrapped) -> int:
        return Action.SLOWER if Action.SLOWER in env_unwrapped.action_type.get_available_actions() else Action.IDLE


def test_expert_labels_from_an_injected_demonstrator():
    demo = FixedDemonstrator()
    env = make_env("merge", seed=0, expert_labels=True, demonstrator=demo)
    check_env_specs(env, seed=0)
    assert env.observation_spec["expert_action"].shape == ()  # a scalar like `action` (docs/CONTRACTS.md)
    assert env.reset()["expert_action"].shape == ()
    rollout = env.rollout(4)
    assert rollout["expert_action"].dtype == torch.int64 and rollout["expert_action"].shape == (4,)
    assert set(rollout["expert_action"].tolist()) <= {Action.SLOWER, Action.IDLE}
    assert demo.resets >= 1
    assert "expert_action" not in make_env("merge", seed=0).reset().keys()


def test_bad_demonstrator_object_is_rejected():
    with pytest.raises(ValueError, match="reset"):
        make_env("highway", expert_labels=True, demonstrator=object())


# ---------------------------------------------------------------------------------------------- episode ends, goals
def _drive(env, policy, max_steps: int = 50):
    """Roll `policy(td) -> action index` until done; the stacked "next" transitions."""
    td = env.reset()
    out = []
    for _ in range(max_steps):
        td["action"] = torch.tensor(policy(td))
        td = env.step(td)
        out.append(td["next"].clone())
        if td["next", "done"].item():
            break
        td = env.step_mdp(td)
    return torch.stack(out)


@pytest.mark.parametrize("name", ["merge", "two-way"])
def test_truncates_exactly_at_the_duration(name):
    # merge-v0 / two-way-v0 never truncate by themselves; `duration` is also a valid override there
    env = make_env(name, seed=0, overrides={"duration": 4}, expert_labels=True)
    nxt = _drive(env, lambda td: int(td["expert_action"]))
    assert not nxt["crashed"].any()
    assert len(nxt) == 4
    assert nxt["truncated"][-1].item() and not nxt["truncated"][:-1].any()
    assert nxt["done"][-1].item()
    if name == "two-way":  # a duration goal: survived the whole episode
        assert nxt["arrived"][-1].item() and not nxt["arrived"][:-1].any()
        assert nxt["route_progress"][-1].item() == pytest.approx(1.0)


def test_merge_passing_the_merge_section_is_arrival():
    assert SCENARIOS["merge"].goal_kind == "pass"
    env = make_env("merge", seed=0, expert_labels=True)
    rollout = env.rollout(30, policy=DemonstratorPolicy(), break_when_any_done=True)
    nxt = rollout["next"]
    road = road_env(env)
    assert nxt["terminated"][-1].item() and not nxt["crashed"].any()
    assert road.vehicle.position[0] > SCENARIOS["merge"].extra["goal_x"]
    assert nxt["arrived"][-1].item() and not nxt["arrived"][:-1].any()
    progress = nxt["route_progress"].squeeze(-1)
    assert progress[-1].item() == 1.0 and (progress[:-1] < 1).all()
    assert (progress[1:] >= progress[:-1]).all() and progress[-2].item() > 0.5


def test_merge_short_episode_is_not_arrival():
    env = make_env("merge", seed=0, overrides={"duration": 3}, expert_labels=True)
    nxt = _drive(env, lambda td: int(td["expert_action"]))
    assert nxt["truncated"][-1].item() and not nxt["arrived"].any()
    assert 0 < nxt["route_progress"][-1].item() < 1


def _exit_policy(take_exit: bool):
    def policy(td):
        mask = td["action_mask"]
        if take_exit and mask[Action.LANE_RIGHT]:
            return Action.LANE_RIGHT
        return Action.FASTER if mask[Action.FASTER] else Action.IDLE

    return policy


def test_exit_progress_stays_below_one_without_taking_the_exit():
    env = make_env("exit", seed=0, overrides={"duration": 30})
    nxt = _drive(env, _exit_policy(take_exit=False))
    road = road_env(env)
    assert road.vehicle.position[0] > 520, "the ego must drive past the exit on the highway"
    assert not nxt["arrived"].any()
    assert (nxt["route_progress"] < 1).all() and nxt["route_progress"][-1].item() > 0.9


def test_exit_command_turns_right_near_the_exit_and_arrival_completes():
    env = make_env("exit", seed=0, overrides={"duration": 30, "vehicles_count": 1})  # nothing to crash into
    td = env.reset()
    road = road_env(env)
    commands, xs, lanes = [], [], []
    nxt = None
    for _ in range(30):
        commands.append(int(td["nav", "command"].argmax()))
        xs.append(float(road.vehicle.position[0]))
        lanes.append(tuple(road.vehicle.lane_index))
        near = xs[-1] < 400 and xs[-1] > 500 - EXIT_COMMAND_DISTANCE
        if near:  # the exit is ahead and the ego is still on the highway
            assert commands[-1] == COMMAND_RIGHT, (xs[-1], lanes[-1])
        if xs[-1] < 500 - EXIT_COMMAND_DISTANCE - 1:
            assert commands[-1] == COMMAND_FOLLOW
        if td["arrived"].item():
            assert commands[-1] == COMMAND_FOLLOW
        # drive right only once told to
        action = Action.LANE_RIGHT if commands[-1] == COMMAND_RIGHT and td["action_mask"][Action.LANE_RIGHT] else (
            Action.FASTER if td["action_mask"][Action.FASTER] else Action.IDLE)
        td["action"] = torch.tensor(action)
        td = env.step(td)
        nxt = td["next"]
        if nxt["done"].item() or nxt["arrived"].item():
            break
        td = env.step_mdp(td)
    assert COMMAND_RIGHT in commands
    assert nxt["arrived"].item() and nxt["route_progress"].item() == 1.0


def test_time_limit_is_the_scenario_duration():
    """highway-env registers two-way-v0 with max_episode_steps=15: a 20 s episode must not end at 15."""
    from envs.make import make_raw_env, scenario_config

    for name in ("two-way", "highway"):
        env = make_raw_env(name, overrides={"duration": 17})
        assert env.spec.max_episode_steps == 17 * scenario_config(get_scenario(name))["policy_frequency"]
        env.close()


def test_intersection_does_not_change_later_episodes():
    """intersection-v0 tunes IDM parameters on the vehicle class; a later highway episode must not see them."""
    def highway_obs():
        torch.manual_seed(0)  # the random actions of rollout()
        env = make_env("highway", seed=3)
        td = env.rollout(5, break_when_any_done=False)
        env.close()
        return td["agents"]

    before = highway_obs()
    inter = make_env("intersection", seed=0)
    inter.reset()
    inter.close()
    assert torch.equal(before, highway_obs())

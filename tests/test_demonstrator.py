"""Demonstrator sanity: available actions, no crash over a few short episodes, policy form."""

import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from envs import make_env
from envs.demonstrator import make_demonstrator
from envs.demonstrator_policy import DemonstratorPolicy
from envs.make import make_raw_env
from envs.scenarios import SCENARIOS

warnings.filterwarnings("ignore", category=DeprecationWarning)



@pytest.mark.parametrize("name", list(SCENARIOS))
def test_rule_driver_short_episodes(name):
    env = make_raw_env(name)
    demo = make_demonstrator(name, seed=0)
    for seed in (7, 8):
        env.reset(seed=seed)
        demo.reset()
        u = env.unwrapped
        for _ in range(6):
            a = demo.act(u)
            assert isinstance(a, int) and a in u.action_type.get_available_actions()
            _, _, term, trunc, _ = env.step(a)
            assert not u.vehicle.crashed, f"{name} seed {seed} crashed at t={u.time}"
            if term or trunc:
                break
    env.close()


def test_labelling_does_not_change_the_episode():
    """Asking for a label must not consume the simulator's random numbers."""
    def run(label):
        env = make_raw_env("roundabout")
        env.reset(seed=3)
        demo = make_demonstrator("roundabout", seed=0)
        u = env.unwrapped
        for _ in range(4):
            if label:
                demo.act(u)
            env.step(1)
        return np.stack([v.position for v in u.road.vehicles])

    np.testing.assert_allclose(run(False), run(True))


def test_intersection_never_changes_lane():
    env = make_raw_env("intersection")
    env.reset(seed=1)
    demo = make_demonstrator("intersection", seed=0)
    for _ in range(4):
        assert demo.act(env.unwrapped) not in (0, 2)
        env.step(1)


def test_lookahead_returns_available_action():
    env = make_raw_env("highway")
    env.reset(seed=2)
    demo = make_demonstrator("highway", kind="lookahead", seed=0)
    a = demo.act(env.unwrapped)
    assert a in env.unwrapped.action_type.get_available_actions()


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown scenario"):
        make_demonstrator("nowhere")
    with pytest.raises(ValueError, match="kind"):
        make_demonstrator("highway", kind="oracle")


def test_policy_copies_expert_action():
    td = TensorDict({"expert_action": torch.tensor([3, 1])}, batch_size=[2])
    out = DemonstratorPolicy()(td)
    assert out["action"].tolist() == [3, 1] and out["action"].shape == (2,)
    with pytest.raises(ValueError, match="expected the batch shape"):
        DemonstratorPolicy()(TensorDict({"expert_action": torch.tensor([[3], [1]])}, batch_size=[2]))
    with pytest.raises(KeyError, match="expert_labels"):
        DemonstratorPolicy()(TensorDict({}, batch_size=[2]))


@pytest.mark.parametrize("seed", [22, 23])
def test_emergency_brake_survives_a_lead_that_stops(seed):
    """Tuning seeds where the lead brakes to a standstill (the scenario's event, applied by make_env): set
    speeds reach down to 0 m/s, so the ego is not stuck at a 20 m/s floor, and the demonstrator does not crash."""
    env = make_env("emergency-brake", seed=seed, expert_labels=True)
    wrapper = env.base_env._env
    assert min(wrapper.env.unwrapped.config["action"]["target_speeds"]) == 0
    scenario = SCENARIOS["emergency-brake"]
    steps = int(scenario.config["duration"] * scenario.config["policy_frequency"]) + 1
    with torch.no_grad():
        rollout = env.rollout(steps, DemonstratorPolicy(), break_when_any_done=True)
    assert wrapper.event.fired and wrapper.event.braking_vehicle.speed == 0.0
    assert not rollout["next", "crashed"].any(), f"crashed on seed {seed}"


@pytest.mark.parametrize("choice, first", [("threshold", 3), ("sustainable", 1)])  # FASTER, IDLE
def test_faster_only_where_the_next_set_speed_is_sustainable(choice, first):
    """One lane, the ego at 25 m/s with a leader at 27 m/s 70 m ahead: IDM toward 30 m/s accelerates
    (+0.5 m/s2, so "threshold" asks FASTER), but at 30 m/s it would brake (-2.7 m/s2), so "sustainable"
    holds 25 m/s instead of cycling FASTER, SLOWER behind the leader."""
    from highway_env.vehicle.behavior import IDMVehicle

    from envs.demonstrator import DriverParams, RuleDemonstrator

    env = make_raw_env("highway", overrides={"lanes_count": 1, "vehicles_count": 1})
    env.reset(seed=0)
    u = env.unwrapped
    ego = u.vehicle
    u.road.vehicles = [ego]
    ego.speed, ego.speed_index = 25.0, 1  # set speeds [20, 25, 30]
    ego.target_speed = 25.0
    lane = u.road.network.get_lane(ego.lane_index)
    s = lane.local_coordinates(ego.position)[0] + 70.0 + ego.LENGTH
    lead = IDMVehicle(u.road, lane.position(s, 0.0), heading=lane.heading_at(s), speed=27.0, target_speed=27.0)
    u.road.vehicles.append(lead)
    demo = RuleDemonstrator("highway", params=DriverParams(speed_choice=choice))
    assert demo._proposals(u, list(u.action_type.get_available_actions()))[0] == first
    env.close()
    with pytest.raises(ValueError, match="speed_choice='smooth': expected one of threshold, sustainable"):
        DriverParams(speed_choice="smooth")


@pytest.mark.parametrize("idle_above_top_speed, first", [(False, 4), (True, 1)])  # SLOWER, IDLE
def test_above_the_top_set_speed_idle_is_enough(idle_above_top_speed, first):
    """intersection-v0's ego starts at 10 m/s, above its top set speed (9 m/s), on a free road (seed 0):
    IDM toward 9 m/s brakes by 1.6 m/s2 (below slower_threshold, so SLOWER: 4.5 m/s); with
    idle_above_top_speed IDM's free-road target is the ego's own speed, and IDLE (9 m/s) comes first."""
    import dataclasses

    from envs.demonstrator import RuleDemonstrator
    from envs.demonstrator.params import SCENARIO_PARAMS

    env = make_raw_env("intersection")
    env.reset(seed=0)
    u = env.unwrapped
    assert u.vehicle.speed > u.vehicle.target_speeds[-1] and u.vehicle.speed_index == len(u.vehicle.target_speeds) - 1
    params = dataclasses.replace(SCENARIO_PARAMS["intersection"], idle_above_top_speed=idle_above_top_speed)
    demo = RuleDemonstrator("intersection", seed=0, params=params)
    assert demo._proposals(u, list(u.action_type.get_available_actions()))[0] == first
    env.close()
    assert SCENARIO_PARAMS["intersection"].idle_above_top_speed  # the teacher's setting


@pytest.mark.parametrize("lead_speed, closing_time, first", [(25.0, 0.0, 4), (25.0, 4.0, 1), (15.0, 4.0, 4)])
def test_slower_only_where_the_leader_is_caught_up_with(lead_speed, closing_time, first):
    """One lane, the ego at 25 m/s (set speed 25) 18 m behind a leader: IDM brakes (below slower_threshold)
    at either leader speed. With slower_closing_time the ego keeps its set speed (IDLE) behind a leader as
    fast as it (the gap does not close) and still asks for SLOWER behind one at 15 m/s (within idm_min_gap
    in 0.8 s)."""
    from highway_env.vehicle.behavior import IDMVehicle

    from envs.demonstrator import DriverParams, RuleDemonstrator

    env = make_raw_env("highway", overrides={"lanes_count": 1, "vehicles_count": 1})
    env.reset(seed=0)
    u = env.unwrapped
    ego = u.vehicle
    u.road.vehicles = [ego]
    ego.speed, ego.speed_index, ego.target_speed = 25.0, 1, 25.0  # set speeds [20, 25, 30]
    lane = u.road.network.get_lane(ego.lane_index)
    s = lane.local_coordinates(ego.position)[0] + 18.0
    u.road.vehicles.append(IDMVehicle(u.road, lane.position(s, 0.0), heading=lane.heading_at(s), speed=lead_speed,
                                      target_speed=lead_speed))
    demo = RuleDemonstrator("highway", params=DriverParams(slower_closing_time=closing_time))
    acc, _front, _rear = demo._lane_acc(u, ego, ego.lane_index, 30.0)
    assert acc < demo.params.slower_threshold
    assert demo._proposals(u, list(u.action_type.get_available_actions()))[0] == first
    env.close()


def test_route_blind_predicts_every_turn_of_a_junction():
    """other_routes: a vehicle on an intersection approach lane may take either of the two turns it did
    not plan (the student cannot see its plan); on a highway lane there is no other route. With
    route_blind the rule driver predicts each approaching vehicle along all three."""
    import dataclasses

    from envs.demonstrator import RuleDemonstrator
    from envs.demonstrator.params import SCENARIO_PARAMS
    from envs.demonstrator.prediction import other_routes

    env = make_raw_env("intersection")
    env.reset(seed=0)
    u = env.unwrapped
    approaching = [v for v in u.road.vehicles[1:] if v.lane_index[0].startswith("o")]
    assert approaching
    for v in approaching:
        routes = other_routes(u.road, v)
        assert len(routes) == 2
        planned_next = v.route[1][:2]
        assert all(r[0] == v.lane_index and r[1][0] == v.lane_index[1] and r[1][:2] != planned_next for r in routes)
    times = np.arange(1, 5, dtype=float)
    blind = RuleDemonstrator("intersection", params=dataclasses.replace(SCENARIO_PARAMS["intersection"], route_blind=True))
    seeing = RuleDemonstrator("intersection")
    n_blind, n_seeing = len(blind._others(u, times)), len(seeing._others(u, times))
    near = [v for v in approaching if np.linalg.norm(v.position - u.vehicle.position) <= seeing.params.look_range]
    assert n_blind == n_seeing + 2 * len(near)
    env.close()
    env = make_raw_env("highway")
    env.reset(seed=0)
    assert other_routes(env.unwrapped.road, env.unwrapped.road.vehicles[1]) == []
    env.close()

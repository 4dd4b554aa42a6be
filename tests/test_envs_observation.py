"""Observation geometry (ego-frame conventions, curved lanes, routes), the emergency brake, multi-process use."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from highway_env.vehicle.kinematics import Vehicle
from torchrl.collectors import MultiSyncCollector

from envs import make_env
from envs.make import env_factory
from envs.observation import COMMAND_FOLLOW
from expertad.contract import Action


def unwrapped(env):
    wrapper = env.base_env._env
    return wrapper, wrapper.env.unwrapped


def _place(road_env, lane_index, ahead):
    ego = road_env.vehicle
    lane = road_env.road.network.get_lane(lane_index)
    s = lane.local_coordinates(ego.position)[0] + ahead
    v = Vehicle(road_env.road, lane.position(s, 0.0), heading=lane.heading_at(s), speed=ego.speed + 5.0)
    road_env.road.vehicles.append(v)
    return v


def test_ego_frame_conventions_on_a_straight_road():
    env = make_env("highway", seed=0, overrides={"lanes_count": 3, "vehicles_count": 1})
    env.reset()
    wrapper, road = unwrapped(env)
    ego = road.vehicle
    road.road.vehicles = [ego]
    _from, _to, lane_id = ego.lane_index
    _place(road, ego.lane_index, 20.0)  # straight ahead
    side = [(lane_id - 1, 4.0), (lane_id + 1, -4.0)]  # left lane: +y, right lane: -y (4 m lanes)
    side = [(i, y) for i, y in side if 0 <= i < 3]
    for i, _ in side:
        _place(road, (_from, _to, i), 10.0)
    obs = wrapper.builder.reset(road)
    agents = obs["agents"][:, -1]  # [K, F] at t
    # slot 0 is the nearest: a side vehicle 10 m ahead (~10.8 m) before the one 20 m ahead
    by_x = {round(float(a[1])): a for a in agents if a[0] > 0}
    ahead = by_x[20]
    np.testing.assert_allclose(ahead[[0, 1, 2, 5, 6]], [1, 20, 0, 1, 0], atol=1e-4)
    np.testing.assert_allclose(ahead[3:5], [ego.speed + 5.0, 0.0], atol=1e-4)  # own velocity, ego axes
    for _, y in side:
        assert abs(by_x[10][2] - y) < 1e-4 or any(abs(a[2] - y) < 1e-4 for a in agents if a[0] > 0)
    bev = obs["bev"][-1]
    assert bev[0, (20 + 16) // 2, 15:17].all()  # 20 m ahead, centred on y = 0
    for _, y in side:
        col = int(np.floor(16 - y))
        assert bev[0, (10 + 16) // 2, col - 1 : col + 1].any()
    assert bev[0, 8, 15:17].sum() == 0  # the ego itself is not drawn
    assert bev[3, 8, 15:17].all()  # but it stands on drivable area
    assert bev[1, (20 + 16) // 2, 15] == pytest.approx(5.0 / 20.0)  # relative longitudinal speed / 20
    assert bev[3, :, 0].sum() == 0 or 3 * 4 < 16  # 3 lanes x 4 m = 12 m wide < the 32 m window
    # the nearest map lane is the ego's own: straight ahead from -10 m to +45 m
    own = obs["map"][0]
    assert own[:, 0].all()
    np.testing.assert_allclose(own[:, 1], np.arange(-10, 50, 5), atol=1.01)
    np.testing.assert_allclose(own[:, 2], 0.0, atol=1e-4)
    np.testing.assert_allclose(own[:, 3:5], np.tile([1.0, 0.0], (12, 1)), atol=1e-5)
    assert obs["nav"]["command"][COMMAND_FOLLOW] == 1
    np.testing.assert_allclose(obs["nav"]["ref_points"], [[1, d, 0] for d in (10, 20, 30, 40, 50)], atol=1e-3)
    np.testing.assert_allclose(obs["ego"][-1], [ego.speed, 1, 0, 0, 0, 0], atol=1e-4)


@pytest.mark.parametrize("name", ["roundabout", "intersection"])
def test_curved_lanes_and_routes(name):
    env = make_env(name, seed=0)
    rollout = env.rollout(4, policy=lambda td: td.set("action", torch.tensor(Action.IDLE)))
    lane_points = rollout["next", "map"]  # [n, M, P, 5]
    valid = lane_points[..., 0] > 0
    # consecutive valid points are 5 m apart in highway-env's lane coordinate: chords of ~5 m on straight and
    # circular lanes (slightly longer on sine lanes, whose coordinate runs along their straight base line)
    both = valid[..., 1:] & valid[..., :-1]
    chord = (lane_points[..., 1:, 1:3] - lane_points[..., :-1, 1:3]).norm(dim=-1)[both]
    assert both.any() and (chord <= 5.5).all() and (chord >= 4.0).all()
    assert (lane_points[..., 4].abs()[valid] > 0.3).any(), "some lanes must curve away from the ego heading"
    ref = rollout["next", "nav", "ref_points"]
    assert (ref[..., 0] == 1).all()
    step = (ref[:, 1:, 1:] - ref[:, :-1, 1:]).norm(dim=-1)
    # 10 m apart along the route; highway-env's roundabout entry/exit sine lanes end up to ~6 m off the ring
    assert (step <= 10.0 + 6.0).all() and (step >= 6.0).all()
    assert (step <= 10.0 + 1e-3).float().mean() > 0.6
    assert rollout["nav", "command"][:, COMMAND_FOLLOW].sum() == 0  # both scenarios have a planned route
    assert (rollout["next", "route_progress"][1:] >= rollout["next", "route_progress"][:-1]).all()


def test_emergency_brake_fires_at_a_seeded_time_and_stops_the_lead():
    triggers = []
    for seed in (11, 11, 12):
        env = make_env("emergency-brake", seed=seed)
        wrapper, road = unwrapped(env)
        triggers.append(wrapper.event.trigger_time)
    assert triggers[0] == triggers[1] != triggers[2]
    duration = road.config["duration"]
    assert all(0.1 * duration <= t <= 0.6 * duration for t in triggers)

    env = make_env("emergency-brake", seed=11)
    wrapper, road = unwrapped(env)
    td = env.reset()
    speeds = []
    for _ in range(int(duration)):
        td["action"] = torch.tensor(Action.SLOWER)
        td = env.step(td)
        if wrapper.event.fired:
            speeds.append(wrapper.event.braking_vehicle.speed)
        if td["next", "done"].item():
            break
        td = env.step_mdp(td)
    assert wrapper.event.fired and road.time >= wrapper.event.trigger_time
    assert len(speeds) >= 3 and speeds[0] > speeds[-1]
    assert speeds[-1] <= 0.5 and min(speeds) >= 0.0  # stops, never reverses


def test_multisync_collector_with_two_workers():
    factories = [functools.partial(env_factory, "merge", seed=s) for s in (0, 1)]
    collector = MultiSyncCollector(factories, policy=None, frames_per_batch=8, total_frames=16)
    try:
        batches = list(collector)
    finally:
        collector.shutdown()
    assert sum(b.numel() for b in batches) == 16
    batch = batches[0]
    for key in ("bev", "action_mask", ("next", "collision_penalty"), ("next", "route_progress")):
        assert key in batch.keys(True)
    assert torch.isfinite(batch["bev"]).all()


@pytest.mark.parametrize("name,action", [("roundabout", 3), ("intersection", Action.IDLE)])
def test_arrival_is_reached_and_sticky(name, action):
    env = make_env(name, seed=0)
    rollout = env.rollout(12, policy=lambda td: td.set("action", torch.tensor(action)), break_when_any_done=True)
    nxt = rollout["next"]
    arrived = nxt["arrived"].squeeze(-1)
    assert not nxt["crashed"].any() and arrived.any()
    first = int(arrived.nonzero()[0])
    assert arrived[first:].all() and not arrived[:first].any()
    assert (nxt["route_progress"][first:] == 1).all() and (nxt["route_progress"][:first] < 1).all()
    assert not rollout["arrived"][0].item() and rollout["route_progress"][0].item() == 0.0


# ----------------------------------------------------------------------------- the agents' turn intent


def _junction_road():
    """a -> b (50 m along +x), then b -> l (towards world -y: the driver's left), b -> r, b -> s."""
    from highway_env.road.lane import StraightLane
    from highway_env.road.road import Road, RoadNetwork

    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0, 0], [50, 0]))
    net.add_lane("b", "l", StraightLane([50, 0], [50, -60]))
    net.add_lane("b", "r", StraightLane([50, 0], [50, 60]))
    net.add_lane("b", "s", StraightLane([50, 0], [120, 0]))
    return Road(net)


@pytest.mark.parametrize("destination, x, expected", [
    ("l", 40.0, "left"), ("r", 40.0, "right"), ("s", 40.0, "straight"),
    ("l", -20.0, "straight"),  # the turn is 70 m ahead, beyond the 50 m horizon
])
def test_turn_intent_follows_the_planned_route(destination, x, expected):
    from highway_env.vehicle.behavior import IDMVehicle

    from envs.observation.intent import INTENT_LEFT, INTENT_RIGHT, INTENT_STRAIGHT, turn_intent

    road = _junction_road()
    v = IDMVehicle(road, [x, 0], heading=0.0, speed=10.0)
    v.plan_route_to(destination)
    names = {INTENT_LEFT: "left", INTENT_STRAIGHT: "straight", INTENT_RIGHT: "right"}
    assert names[turn_intent(v, road.network)] == expected
    v.route = []  # no plan beyond its lane: what the lane does
    assert turn_intent(v, road.network) == INTENT_STRAIGHT


def test_agent_intent_adds_three_features_and_changes_nothing_else():
    from envs.observation import ObservationConfig

    plain = make_env("intersection", seed=4)
    told = make_env("intersection", seed=4, obs_config=ObservationConfig(agent_intent=True))
    a, b = plain.reset(), told.reset()
    seen_turns = set()
    for step in range(6):
        assert b["agents"].shape == (8, 4, 10) and a["agents"].shape == (8, 4, 7)
        assert torch.equal(b["agents"][..., :7], a["agents"])
        for key in ("bev", "map", "ego", ("nav", "ref_points"), "action_mask"):
            assert torch.equal(a[key], b[key]), key
        intent = b["agents"][..., 7:]
        present = b["agents"][..., 0] > 0
        # one-hot where an agent is present (all within the intent radius here), zero where absent
        assert torch.equal(intent.sum(-1), present.float())
        seen_turns |= {int(i) for i in intent[present].argmax(-1).tolist()}
        assert told.observation_spec["agents"].is_in(b["agents"])
        action = torch.tensor(Action.IDLE if step % 2 else Action.SLOWER)
        a = plain.step(a.set("action", action))["next"]
        b = told.step(b.set("action", action.clone()))["next"]
    assert len(seen_turns) >= 2, seen_turns  # intersection's vehicles do not all go straight


def test_observation_config_from_shapes_round_trips_and_names_bad_shapes():
    from envs.observation import ObservationConfig
    from expertad.errors import InputError

    for config in (ObservationConfig(), ObservationConfig(agent_intent=True), ObservationConfig(agents_count=5, history=3)):
        assert ObservationConfig.from_shapes(config.shapes) == config
    shapes = dict(ObservationConfig().shapes)
    shapes["agents"] = (8, 4, 9)
    with pytest.raises(InputError, match="agents has 9 features, expected 7 or 10"):
        ObservationConfig.from_shapes(shapes)
    shapes["agents"], shapes["ego"] = (8, 4, 7), (4, 5)
    with pytest.raises(InputError, match=r"ego \[4, 5\] \(would be \[4, 6\]\)"):
        ObservationConfig.from_shapes(shapes)

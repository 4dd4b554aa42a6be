"""The per-process pool of lane caches: roads with the same geometry share one LaneCache, and sharing
changes no observation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from highway_env.road.lane import StraightLane
from highway_env.road.road import RoadNetwork

import envs.observation.builder
from envs import make_env
from envs.observation import LaneCache, lane_cache_for
from expertad.contract import Action


def _builder(env):
    return env.base_env._env.builder


def _flat(td):
    return {k: v.clone() for k, v in td.items(include_nested=True, leaves_only=True)}


@pytest.mark.parametrize("name", ["highway", "roundabout", "merge"])
def test_resets_share_the_cache_and_observations_are_unchanged(name, monkeypatch):
    shared = make_env(name, seed=3)
    shared.reset()
    first = _builder(shared).lanes
    # a second env of the same scenario (same process) and a new episode reuse it
    other = make_env(name, seed=4)
    other.reset()
    assert _builder(other).lanes is first
    shared.reset()
    assert _builder(shared).lanes is first

    # the same episode with a private cache per reset gives identical observations
    def rollout(env):
        td = env.reset()
        out = [_flat(td)]
        for _ in range(6):
            td["action"] = torch.tensor(Action.IDLE)
            td = env.step(td)
            out.append(_flat(td["next"]))
            td = env.step_mdp(td)
        return out

    a = make_env(name, seed=11)
    with_pool = rollout(a)
    # (the builder looks the pool up in its own module)
    monkeypatch.setattr(envs.observation.builder, "lane_cache_for", lambda network, spacing, tile: LaneCache(
        network, spacing, tile))
    b = make_env(name, seed=11)
    without_pool = rollout(b)
    assert _builder(b).lanes is not first
    for x, y in zip(with_pool, without_pool):
        assert x.keys() == y.keys()
        for key in x:
            assert torch.equal(x[key], y[key]), key


def test_different_geometry_gets_its_own_cache():
    a = make_env("highway", seed=0, overrides={"lanes_count": 3})
    b = make_env("highway", seed=0, overrides={"lanes_count": 5})
    a.reset()
    b.reset()
    la, lb = _builder(a).lanes, _builder(b).lanes
    assert la is not lb
    assert len(la.lanes) == 3 and len(lb.lanes) == 5


def test_unknown_lane_types_are_never_shared():
    class OddLane(StraightLane):
        pass

    net = RoadNetwork()
    net.add_lane("a", "b", OddLane(np.array([0.0, 0.0]), np.array([50.0, 0.0])))
    assert lane_cache_for(net, 1.0, 50.0) is not lane_cache_for(net, 1.0, 50.0)
    plain = RoadNetwork()
    plain.add_lane("a", "b", StraightLane(np.array([0.0, 0.0]), np.array([50.0, 0.0])))
    assert lane_cache_for(plain, 1.0, 50.0) is lane_cache_for(plain, 1.0, 50.0)

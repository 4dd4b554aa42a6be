"""The accelerated highway-env step (`envs.fast_sim`, `make_env(fast_sim=True)`) gives the stock results.

Stock and accelerated envs run in lockstep in one process on the same seeds and actions, whole episodes:
every vehicle's position, speed and heading (max abs difference <= 1e-9; in practice 0), crash flags and
lanes, rewards, infos and episode ends; then the full TorchRL TensorDicts of `make_env` (observations, facts,
demonstrator labels, the emergency-brake event), overrides, the tie rules of the neighbour search, copies,
the scoping (fast_sim=False is stock highway-env) and the refusal of an unknown highway-env.
"""

from __future__ import annotations

import copy
import json
import math
import pickle

import numpy as np
import pytest
import torch
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.objects import Landmark, Obstacle

import envs.fast_sim.upstream as upstream
from envs import SCENARIOS, make_env
from envs.fast_sim import UnsupportedHighwayEnv, accelerate, is_accelerated
from envs.fast_sim.road import FastRoad, FastRoadNetwork, Snapshot
from envs.make import make_raw_env
from envs.simulator import restore_vehicle_class_defaults, unwrapped_env
from expertad.contract import Action
from trainers.bench import sim as bench_sim

TOL = 1e-9
SEEDS = range(10)
# seeds 0-3: random actions; 4-6: SLOWER, SLOWER, IDLE, ...; 7-9: a fixed cycle of every action
CYCLE = [Action.FASTER, Action.LANE_LEFT, Action.IDLE, Action.LANE_RIGHT, Action.SLOWER]


def _actions(seed: int):
    rng = np.random.default_rng(1000 + seed)
    t = 0
    while True:
        if seed < 4:
            yield int(rng.integers(len(Action)))
        elif seed < 7:
            yield int(Action.SLOWER if t % 3 < 2 else Action.IDLE)
        else:
            yield int(CYCLE[t % len(CYCLE)])
        t += 1


def _vehicles(uw) -> list[tuple]:
    return [(v.position.copy(), float(v.speed), float(v.heading), bool(v.crashed), tuple(v.lane_index))
            for v in uw.road.vehicles + uw.road.objects]


def _same(a, b, where: str) -> None:
    """Equal, floats to TOL, recursively (dicts, sequences, arrays)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)) and not isinstance(a, str):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.shape == b.shape and (a.dtype.kind == "f" or np.array_equal(a, b)), where
        if a.dtype.kind == "f":
            assert np.abs(a - b).max(initial=0.0) <= TOL, where
    elif isinstance(a, (float, np.floating)) and not isinstance(a, bool):
        assert abs(float(a) - float(b)) <= TOL or (math.isnan(a) and math.isnan(b)), (where, a, b)
    else:
        assert a == b, (where, a, b)


def _lockstep(name: str, seed: int, overrides: dict | None = None) -> tuple[int, float]:
    """Run stock and accelerated raw envs side by side for one whole episode; (steps, max abs difference)."""
    stock = make_raw_env(name, overrides, fast_sim=False)
    fast = make_raw_env(name, overrides, fast_sim=True)
    worst = 0.0
    outs = []
    for env in (stock, fast):
        restore_vehicle_class_defaults(env.unwrapped.config)
        outs.append(env.reset(seed=seed))
    # (not the reset info: highway-env computes it for action_space.sample(), from an unseeded generator)
    _same(_vehicles(stock.unwrapped), _vehicles(fast.unwrapped), f"{name}/{seed} reset")
    actions = _actions(seed)
    steps = 0
    while True:
        action = next(actions)
        a, b = stock.step(action), fast.step(action)
        steps += 1
        va, vb = _vehicles(stock.unwrapped), _vehicles(fast.unwrapped)
        where = f"{name}/{seed} step {steps}"
        assert len(va) == len(vb), where
        for x, y in zip(va, vb):
            assert x[3:5] == y[3:5], (where, "crash / lane", x, y)
            worst = max(worst, float(np.abs(x[0] - y[0]).max()), abs(x[1] - y[1]), abs(x[2] - y[2]))
        assert worst <= TOL, (where, worst)
        _same(a[1:], b[1:], where)  # reward, terminated, truncated, info
        if a[2] or a[3]:
            break
    stock.close()
    fast.close()
    return steps, worst


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_whole_episodes_match_stock(name):
    lengths = []
    for seed in SEEDS:
        steps, worst = _lockstep(name, seed)
        assert worst <= TOL
        lengths.append(steps)
    # some episodes run to the time limit (not only to an early crash)
    assert max(lengths) >= min(10, SCENARIOS[name].config["duration"]), lengths


@pytest.mark.parametrize("name, overrides", [
    ("highway", {"lanes_count": 5, "vehicles_count": 35, "duration": 12}),
    ("highway-dense", {"lanes_count": 2, "vehicles_count": 20, "duration": 10}),
    ("exit", {"lanes_count": 4, "vehicles_count": 30, "duration": 10}),
    ("emergency-brake", {"vehicles_count": 25, "duration": 10}),
    ("roundabout", {"duration": 6}),
    ("intersection", {"duration": 8, "initial_vehicle_count": 14}),
    ("merge", {"duration": 8}),
    ("two-way", {"duration": 8}),
])
def test_overrides_match_stock(name, overrides):
    for seed in (0, 5, 8):
        assert _lockstep(name, seed, overrides)[1] <= TOL


def _flat(td) -> dict:
    return {k: v.clone() for k, v in td.items(include_nested=True, leaves_only=True)}


def _rollout(name: str, seed: int, fast_sim: bool, expert_labels: bool) -> list[dict]:
    env = make_env(name, seed=seed, fast_sim=fast_sim, expert_labels=expert_labels)
    td = env.reset()
    out = [_flat(td)]
    actions = _actions(seed)
    while True:
        td["action"] = torch.tensor(next(actions))
        td = env.step(td)
        out.append(_flat(td["next"]))
        if td["next", "done"].item():
            break
        td = env.step_mdp(td)
    env.close()
    return out


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_make_env_tensordicts_match_stock(name):
    """Observations, episode facts (ego_world, agents_world, crashes, arrival), rewards and the
    demonstrator's labels of the TorchRL env, leaf by leaf."""
    for seed in (4, 8):
        stock = _rollout(name, seed, fast_sim=False, expert_labels=seed == 4)
        fast = _rollout(name, seed, fast_sim=True, expert_labels=seed == 4)
        assert len(stock) == len(fast)
        for t, (x, y) in enumerate(zip(stock, fast)):
            assert x.keys() == y.keys()
            for key in x:
                if x[key].is_floating_point():
                    assert (x[key] - y[key]).abs().max().item() <= TOL, (name, seed, t, key)
                else:
                    assert torch.equal(x[key], y[key]), (name, seed, t, key)


def test_emergency_brake_event_fires_on_the_accelerated_road():
    env = make_env("emergency-brake", seed=4, fast_sim=True)
    wrapper = env.base_env._env
    td = env.reset()
    for _ in range(20):
        td["action"] = torch.tensor(int(Action.IDLE))
        td = env.step(td)
        if td["next", "done"].item():
            break
        td = env.step_mdp(td)
    assert wrapper.event.fired  # the braking vehicle (a project class) went through the accelerated road


def test_fast_sim_false_is_stock_in_the_same_process():
    fast = make_raw_env("intersection", fast_sim=True)
    stock = make_raw_env("intersection", fast_sim=False)
    fast.reset(seed=0)
    stock.reset(seed=0)
    assert is_accelerated(fast) and not is_accelerated(stock)
    assert "_reset" not in stock.unwrapped.__dict__
    assert type(stock.unwrapped.road).__module__.startswith("highway_env.")
    assert type(stock.unwrapped.road.network) is RoadNetwork
    assert type(fast.unwrapped.road).__module__ == "envs.fast_sim.road"
    assert type(fast.unwrapped.road.network) is FastRoadNetwork
    # highway-env's own classes are untouched
    assert Road.act.__module__ == "highway_env.road.road" and IDMVehicle.act.__module__ == "highway_env.vehicle.behavior"
    # make_env's default is the accelerated step
    assert is_accelerated(unwrapped_env(make_env("highway", seed=0)))
    assert not is_accelerated(unwrapped_env(make_env("highway", seed=0, fast_sim=False)))


def test_a_deep_copy_stays_accelerated_and_identical():
    """The look-ahead demonstrator simulates on copy.deepcopy(env)."""
    env = make_raw_env("highway", fast_sim=True)
    env.reset(seed=3)
    sim = copy.deepcopy(env.unwrapped)
    assert is_accelerated(sim) and sim._reset.env is sim
    stock = copy.deepcopy(env.unwrapped)
    stock.road.__class__, stock.road.network.__class__ = Road, RoadNetwork
    for _ in range(8):
        sim.step(int(Action.FASTER))
        stock.step(int(Action.FASTER))
        for x, y in zip(_vehicles(sim), _vehicles(stock)):
            assert np.array_equal(x[0], y[0]) and x[1:5] == y[1:5]
    sim.reset(seed=4)
    assert type(sim.road) is FastRoad
    # and so does a pickled one
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert is_accelerated(clone) and clone._reset.env is clone
    clone.reset(seed=5)
    assert type(clone.road) is FastRoad


def _road_with_ties() -> Road:
    network = RoadNetwork.straight_road_network(lanes=2, length=500.0)
    road = Road(network=network, np_random=np.random.RandomState(0))
    lane = network.get_lane(("0", "1", 0))
    for s in (50.0, 80.0, 80.0, 80.0, 20.0, 20.0, 110.0, 50.0):
        road.vehicles.append(IDMVehicle(road, lane.position(s, 0.5), 0.0, 20.0))
    road.objects.append(Obstacle(road, lane.position(80.0, -0.5)))
    road.objects.append(Landmark(road, lane.position(65.0, 0.0)))
    road.objects.append(Obstacle(road, lane.position(140.0, 3.5)))  # off this lane (next lane)
    return road


def test_neighbour_search_keeps_highway_env_tie_rules():
    road = _road_with_ties()
    lane_indexes = [("0", "1", 0), ("0", "1", 1)]
    expected = {(id(v), li): Road.neighbour_vehicles(road, v, li) for v in road.vehicles for li in lane_indexes}
    road.__class__ = FastRoad
    road.network.__class__ = FastRoadNetwork
    road._snapshot = Snapshot(road)
    for v in road.vehicles:
        for li in lane_indexes:
            assert road.neighbour_vehicles(v, li) == expected[(id(v), li)], li
    # a vehicle that is not on the road (e.g. a virtual one) is projected as highway-env does
    ghost = IDMVehicle(road, road.network.get_lane(lane_indexes[0]).position(80.0, 0.0), 0.0, 10.0)
    assert road.neighbour_vehicles(ghost, lane_indexes[0]) == Road.neighbour_vehicles(road, ghost, lane_indexes[0])


def test_unknown_highway_env_is_refused(monkeypatch):
    monkeypatch.setattr(upstream, "_CHECKED", [])
    changed = dict(upstream.source_hashes(), **{"Road.neighbour_vehicles": "0" * 16})
    monkeypatch.setattr(upstream, "source_hashes", lambda: changed)
    with pytest.raises(UnsupportedHighwayEnv, match=r"Road\.neighbour_vehicles.*fast_sim=False"):
        make_raw_env("highway", fast_sim=True)
    make_raw_env("highway", fast_sim=False)  # stock highway-env needs no check


def test_unexpected_numerics_are_refused(monkeypatch):
    monkeypatch.setattr(upstream, "_CHECKED", [])
    monkeypatch.setattr(upstream, "_numerics_ok", lambda: "np.vecdot differs from np.dot on 2-vectors")
    with pytest.raises(UnsupportedHighwayEnv, match="vecdot"):
        accelerate(make_raw_env("highway", fast_sim=False))


def test_installed_release_is_known():
    assert upstream.source_hashes() in upstream.KNOWN.values()


def test_bench_sim_prints_both_timings_and_the_ratio(capsys):
    assert bench_sim.main(["--scenarios", "two-way", "--steps", "3", "--warmup", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    row = out["scenarios"]["two-way"]
    assert row["stock_ms"] > 0 and row["fast_ms"] > 0 and row["ratio"] == pytest.approx(row["stock_ms"] / row["fast_ms"])

"""The search teacher: it plans on simulator copies without touching the simulator, values crashes as
crashes, overrules the rule driver only where it must, and is reproducible."""

import math
import warnings

import numpy as np
import pytest

from envs.demonstrator import DEMONSTRATOR_KINDS, SearchDemonstrator, SearchParams, make_demonstrator
from envs.demonstrator.params import TEACHER_KINDS, teacher_kind
from envs.demonstrator.search import CRASH_VALUE
from envs.make import make_raw_env
from envs.scenarios import SCENARIOS
from envs.simulator import lanes_to_exit
from expertad.contract import Action

warnings.filterwarnings("ignore", category=DeprecationWarning)

FAST = SearchParams(depth=2, beam=1, fallback=1)  # a small search: the mechanics, not the driving


def _world(u):
    vehicles = u.road.vehicles
    return (np.stack([v.position for v in vehicles]), np.array([v.speed for v in vehicles]),
            np.array([v.heading for v in vehicles]), u.np_random.bit_generator.state, u.steps, u.time)


def test_search_leaves_the_simulator_untouched():
    env = make_raw_env("intersection")
    env.reset(seed=4)
    u = env.unwrapped
    before = _world(u)
    demo = SearchDemonstrator("intersection", seed=0, params=FAST)
    action = demo.act(u)
    after = _world(u)
    assert action in u.action_type.get_available_actions()
    for a, b in zip(before[:3], after[:3]):
        np.testing.assert_array_equal(a, b)
    assert before[3:] == after[3:], "the search consumed the simulator's random numbers or advanced its clock"


def test_a_plan_into_a_stopped_car_is_valued_as_a_crash():
    """A stopped car 20 m ahead of the ego at 25 m/s: braking in lane cannot avoid it, a lane change can;
    the search values the in-lane actions as crashes and overrules a rule driver that holds its lane."""
    env = make_raw_env("highway", overrides={"vehicles_count": 1, "lanes_count": 3})
    env.reset(seed=0)
    u = env.unwrapped
    ego = u.vehicle
    ego.lane_index = ego.target_lane_index = ("0", "1", 1)
    ego.lane = u.road.network.get_lane(ego.lane_index)
    ego.position = ego.lane.position(100.0, 0.0)
    ego.heading = ego.lane.heading_at(100.0)
    ego.speed = 25.0
    other = next(v for v in u.road.vehicles if v is not ego)
    other.lane_index = other.target_lane_index = ego.lane_index
    other.lane = ego.lane
    other.position = ego.lane.position(120.0, 0.0)
    other.heading, other.speed, other.target_speed = ego.heading, 0.0, 0.0
    demo = SearchDemonstrator("highway", seed=0, params=SearchParams(depth=2, beam=1, fallback=2))
    values = demo.search(u)
    assert values[Action.FASTER] < CRASH_VALUE + 100 and values[Action.IDLE] < CRASH_VALUE + 100
    assert max(values[Action.LANE_LEFT], values[Action.LANE_RIGHT]) > 0.0

    class HoldLane:
        def act(self, env):
            return Action.IDLE

        def reset(self):
            pass

    demo.rule = HoldLane()
    assert demo.act(u) in (Action.LANE_LEFT, Action.LANE_RIGHT)
    assert demo.overruled == 1 and demo.decisions == 1
    assert demo.rule_action == Action.IDLE  # what the overrule replaced


def test_keeps_the_rule_action_when_it_is_as_good():
    """On an open road every plan is about as good: the rule driver's choice stands."""
    env = make_raw_env("highway", overrides={"vehicles_count": 1})
    env.reset(seed=1)
    u = env.unwrapped
    demo = SearchDemonstrator("highway", seed=0, params=SearchParams(depth=2, beam=1, fallback=1, tolerance=math.inf))
    assert demo.act(u) == demo.rule.act(u) and demo.overruled == 0


def test_same_seed_same_decisions():
    def run():
        env = make_raw_env("roundabout")
        env.reset(seed=5)
        demo = SearchDemonstrator("roundabout", seed=3, params=FAST)
        out = []
        for _ in range(3):
            a = demo.act(env.unwrapped)
            out.append(a)
            env.step(a)
        return out, np.stack([v.position for v in env.unwrapped.road.vehicles])

    (a1, p1), (a2, p2) = run(), run()
    assert a1 == a2
    np.testing.assert_array_equal(p1, p2)


def test_teacher_kind_per_scenario():
    assert set(TEACHER_KINDS) == set(SCENARIOS)
    assert set(TEACHER_KINDS.values()) <= {"rule", "search"}
    for name in SCENARIOS:
        demo = make_demonstrator(name, kind="teacher", seed=0)
        assert demo.kind == teacher_kind(name)
    assert "teacher" in DEMONSTRATOR_KINDS
    with pytest.raises(ValueError, match="search"):
        make_demonstrator("highway", kind="oracle")


def test_config_names_a_bad_demonstrator_kind():
    from trainers.common.cli import compose_config
    from trainers.config import ConfigError, validate_config

    cfg = compose_config("bc", ["run_dir=/tmp/x", "dagger.rounds=1", "dagger.demonstrator=oracle",
                                "data.default.demonstrator=robot"])
    with pytest.raises(ConfigError) as info:
        validate_config(cfg, "bc")
    text = str(info.value)
    assert "dagger.demonstrator" in text and "oracle" in text and "data.default.demonstrator" in text
    assert "teacher" in text  # what was expected
    validate_config(compose_config("bc", ["run_dir=/tmp/x", "recipe=bc_all_scenarios_teacher"]), "bc")


def test_exit_plans_that_change_lanes_earlier_are_worth_more_with_lane_urgency():
    """lane_urgency charges the lane changes still needed after every decision of a plan: of two plans
    ending in the same state with the same progress, the one that left its lane changes for later
    (more lane debt) is worth less; without urgency both are worth the same."""
    from envs.demonstrator.search import _Plan

    env = make_raw_env("exit")
    env.reset(seed=0)
    u = env.unwrapped
    lanes = lanes_to_exit(u)
    assert lanes == 6  # the ego starts in the leftmost of six lanes
    urgent = SearchDemonstrator("exit", seed=0, params=SearchParams(lane_urgency=20.0))
    early, late = _Plan(u, 50.0, None, lane_debt=6.0), _Plan(u, 50.0, None, lane_debt=15.0)
    assert urgent._value(early) == pytest.approx(50.0 - 60.0 * lanes - 20.0 * 6.0)
    assert urgent._value(late) == pytest.approx(50.0 - 60.0 * lanes - 20.0 * 15.0)
    flat = SearchDemonstrator("exit", seed=0, params=SearchParams(lane_urgency=0.0))
    assert flat._value(early) == flat._value(late)
    # the debt a child plan carries is its parent's plus the lane changes left after its decision
    child = urgent._child(_Plan(u, 0.0, None, lane_debt=3.0), int(Action.LANE_RIGHT))
    assert child.lane_debt == pytest.approx(3.0 + lanes_to_exit(child.sim))
    assert lanes_to_exit(child.sim) == lanes - 1


@pytest.mark.parametrize("scenario, tolerance", [("highway-dense", 1000.0), ("roundabout", 10.0)])
def test_early_accept_decides_as_the_full_search(scenario, tolerance):
    """`act` stops searching once the rule driver's plan is within the tolerance of `value_bound`; its
    decisions are those of the full search (every first action searched) at every state of an episode,
    and with a large tolerance most decisions are taken early."""
    params = SearchParams(depth=2, beam=1, fallback=1, tolerance=tolerance)
    env = make_raw_env(scenario)
    env.reset(seed=7)
    u = env.unwrapped
    demo = SearchDemonstrator(scenario, seed=0, params=params)
    reference = SearchDemonstrator(scenario, seed=0, params=params)  # a second rule driver, called alike
    for _ in range(4):
        action = demo.act(u)
        default = int(reference.rule.act(u))
        values = reference.search(u)
        assert max(values.values()) <= reference.value_bound(u)
        assert action == reference.decide(default, values)[0]
        _obs, _r, done, truncated, _info = env.step(action)
        if done or truncated:
            break
    if tolerance > 100:
        assert demo.accepted_early >= 1
    else:
        assert demo.accepted_early == 0  # 10 m below a bound of hundreds of metres: never early


def test_decide_keeps_the_rule_action_within_the_tolerance():
    demo = SearchDemonstrator("highway", seed=0, params=SearchParams(tolerance=10.0))
    idle, faster = int(Action.IDLE), int(Action.FASTER)
    assert demo.decide(idle, {idle: 100.0, faster: 109.0}) == (idle, False)
    assert demo.decide(idle, {idle: 100.0, faster: 111.0}) == (faster, True)
    assert demo.decide(idle, {faster: 5.0}) == (faster, True)  # the rule driver's action unavailable

"""Closed-loop metrics (trainers.evaluation.metrics) on hand-made episode records with known answers."""

from __future__ import annotations

import math

import pytest

from trainers.evaluation.metrics import (
    EpisodeRecord,
    aggregate,
    driving_score,
    episode_mean_abs_jerk,
    episode_mean_speed,
    episode_return,
    expert_names_for,
    expert_usage,
    is_success,
    jerk,
    offroad_events,
    paired_comparison,
    route_completion,
    summarize,
    time_to_collision,
    ttc_violation_share,
)
from trainers.evaluation.stats import mean_interval


def make_episode(**kw) -> EpisodeRecord:
    base = dict(
        scenario="highway",
        seed=0,
        goal_kind="duration",
        steps=10,
        max_steps=10,
        crashed=False,
        vehicle_collisions=0,
        offroad_events=0,
        on_road_at_end=True,
        arrived=False,
        route_progress=0.0,
    )
    base.update(kw)
    return EpisodeRecord(**base)


def test_route_completion_duration_and_route_goals():
    assert route_completion(make_episode(steps=4, max_steps=10)) == pytest.approx(0.4)
    assert route_completion(make_episode(steps=12, max_steps=10)) == 1.0
    assert route_completion(make_episode(goal_kind="arrival", steps=3, route_progress=0.25)) == 0.25
    assert route_completion(make_episode(goal_kind="exit", route_progress=0.5, arrived=True)) == 1.0
    # merge-v0 ends the episode itself once the merge section is passed: that is the full task.
    assert route_completion(make_episode(steps=12, max_steps=20, reached_end=True)) == 1.0
    assert route_completion(make_episode(steps=12, max_steps=20, reached_end=True, crashed=True)) == 0.6
    with pytest.raises(ValueError, match="max_steps"):
        route_completion(make_episode(max_steps=0))


def test_success_requires_goal_no_crash_and_on_road():
    assert is_success(make_episode())
    assert not is_success(make_episode(steps=9))  # did not last the whole duration
    assert is_success(make_episode(steps=9, reached_end=True))  # the env ended the task early (merge)
    assert not is_success(make_episode(crashed=True, vehicle_collisions=1))
    assert not is_success(make_episode(on_road_at_end=False))
    assert is_success(make_episode(goal_kind="arrival", steps=5, arrived=True))
    assert not is_success(make_episode(goal_kind="arrival", steps=10, arrived=False))


def test_driving_score_applies_carla_penalties():
    assert driving_score(make_episode()) == 1.0
    ep = make_episode(steps=5, crashed=True, vehicle_collisions=1, offroad_events=2)
    assert driving_score(ep) == pytest.approx(0.5 * 0.60 * 0.65**2)


def test_speed_return_ttc_and_jerk():
    ep = make_episode(
        speeds=[10.0, 20.0, 30.0],
        rewards=[1.0, 0.5, -2.0],
        ttc=[math.inf, 1.0, 1.49, 1.5],
        accelerations=[0.0, 2.0, -1.0],
        dt=0.5,
    )
    assert episode_mean_speed(ep) == pytest.approx(20.0)
    assert episode_return(ep) == pytest.approx(-0.5)
    assert ttc_violation_share(ep) == pytest.approx(0.5)  # 1.0 and 1.49 are below 1.5 s
    assert jerk([0.0, 2.0, -1.0], 0.5) == pytest.approx([4.0, -6.0])
    assert episode_mean_abs_jerk(ep) == pytest.approx(5.0)
    assert episode_mean_abs_jerk(make_episode(accelerations=[1.0])) == 0.0


def test_offroad_events_count_transitions():
    assert offroad_events([True, False, False, True, False]) == 2
    assert offroad_events([False, False], start_on_road=False) == 0
    assert offroad_events([]) == 0


def test_time_to_collision():
    assert time_to_collision(20.0, 15.0, 5.0) == pytest.approx(2.0)
    assert time_to_collision(20.0, 5.0, 15.0) == math.inf
    assert time_to_collision(-1.0, 5.0, 5.0) == 0.0


def test_summarize_known_answers():
    episodes = [
        make_episode(seed=0, speeds=[10.0], rewards=[1.0], latencies_ms=[1.0, 3.0], expert_counts=[2, 0]),
        make_episode(seed=1, steps=5, crashed=True, vehicle_collisions=1, speeds=[20.0], rewards=[3.0],
                     latencies_ms=[2.0], expert_counts=[1, 1]),
    ]
    out = summarize(episodes, expert_names=["a", "b"])
    assert out["episodes"] == 2
    assert out["collision_rate"] == 0.5 and out["success_rate"] == 0.5
    assert out["route_completion"] == pytest.approx(0.75)
    assert out["driving_score"] == pytest.approx((1.0 + 0.5 * 0.6) / 2)
    assert out["mean_speed"] == 15.0 and out["mean_return"] == 2.0
    assert out["latency_ms"]["median"] == 2.0 and out["latency_ms"]["decisions"] == 3
    assert out["expert_usage"] == pytest.approx({"a": 3 / 15, "b": 1 / 15})
    assert out["collision_rate_ci"][0] < 0.5 < out["collision_rate_ci"][1]
    with pytest.raises(ValueError):
        summarize([])


def test_expert_usage_empty_for_dense_policies():
    assert expert_usage([make_episode()]) == {}


def test_expert_names_follow_the_model_config():
    assert expert_names_for(8)[:2] == ["tracking", "mapping"] and len(expert_names_for(8)) == 8
    assert expert_names_for(3) == ["expert_0", "expert_1", "expert_2"]


def test_aggregate_per_scenario_group_overall():
    episodes = [
        make_episode(scenario="highway", seed=0),
        make_episode(scenario="two-way", seed=0, crashed=True, vehicle_collisions=1, steps=5),
        make_episode(scenario="merge", seed=0),
    ]
    skills = {"highway": "overtake", "two-way": "overtake", "merge": "merge"}
    out = aggregate(episodes, skills)
    assert set(out["scenarios"]) == {"highway", "two-way", "merge"}
    assert out["groups"]["overtake"]["episodes"] == 2
    assert out["groups"]["overtake"]["collision_rate"] == 0.5
    assert out["groups"]["merge"]["collision_rate"] == 0.0
    assert out["overall"]["collision_rate"] == pytest.approx(1 / 3)


def test_paired_comparison_matches_on_scenario_and_seed():
    a = [make_episode(seed=s, steps=5, rewards=[0.0]) for s in range(4)]
    b = [make_episode(seed=s, steps=10, rewards=[1.0]) for s in range(1, 5)]  # seed 4 has no partner
    out = paired_comparison(a, b)
    assert out["pairs"] == 3
    assert out["driving_score"]["mean_diff"] == pytest.approx(0.5)
    assert out["driving_score"]["wins"] == 3 and out["driving_score"]["p_value"] == pytest.approx(0.25)
    assert out["return"]["mean_diff"] == pytest.approx(1.0)


def test_record_round_trips_through_json_dict():
    ep = make_episode(ttc=[math.inf, 2.0])
    data = ep.to_dict()
    assert data["ttc"] == [None, 2.0]
    assert EpisodeRecord.from_dict(data) == ep


def test_bounded_mean_interval_is_clipped():
    _, (lo, hi) = mean_interval([0.0, 1.0], bounds=(0.0, 1.0))
    assert (lo, hi) == (0.0, 1.0)
    out = summarize([make_episode(steps=1), make_episode(steps=10)])
    assert out["driving_score_ci"][0] >= 0.0 and out["driving_score_ci"][1] <= 1.0

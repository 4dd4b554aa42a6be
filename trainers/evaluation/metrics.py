"""Closed-loop driving metrics: pure functions over per-episode records (definitions: docs/evaluation.md).

- collision rate (CR): share of episodes that end in a crash.
- success rate (SR): share of episodes with no crash, still on the road at the end, that reach the
  scenario's goal: the env's `arrived` fact for route goals ("arrival", "exit", "pass"), else the
  full episode duration.
- route completion (RC): furthest progress along the route where the scenario has a route end
  (the env's `route_progress` fact; 1 once `arrived`), else steps survived over the episode limit
  (1 when the env's `arrived` fact says the episode reached its time limit without a crash); averaged.
- driving score (DS): per episode RC x 0.60^vehicle_collisions x 0.65^offroad_events, averaged
  (CARLA leaderboard penalties).
- mean speed [m/s], mean return, share of steps with time-to-collision < 1.5 s, mean |jerk| [m/s^3].

Per-episode quantities (speed, TTC share, |jerk|, return, DS, RC) are computed per episode and then
averaged over episodes, so every episode weighs the same and the confidence interval is over
episodes. Groups (skill groups, overall) pool their episodes. Intervals and tests: `stats`.

Paired comparison of two policies on the shared seeds: episodes are matched on (scenario, seed);
the per-pair differences (B - A) of DS and return get a mean with a Student-t interval and an exact
two-sided sign test (ties dropped).

No env or model code here: the records are filled by `trainers.evaluation.rollout`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from expertad.config import EXPERT_NAMES
from trainers.evaluation.stats import mean_interval, percentile, sign_test, wilson_interval

# CARLA leaderboard infraction coefficients used by DS.
VEHICLE_COLLISION_PENALTY = 0.60
OFFROAD_PENALTY = 0.65
# A step counts as a TTC violation below this time to collision [s].
TTC_THRESHOLD_S = 1.5

UNIT_METRICS = ("route_completion", "driving_score", "ttc_violation_rate")  # per-episode values in [0, 1]
UNIT_BOUNDS = (0.0, 1.0)


@dataclass
class EpisodeRecord:
    """What one closed-loop episode leaves behind; one value per policy decision in the lists.

    scenario:        registry name.
    seed:            the reset seed of the episode (pairs episodes across policies).
    goal_kind:       "duration" | "arrival" | "exit" | "pass" (the scenario's, see envs/scenarios.py);
                     every kind but "duration" is a route goal (RC = route_progress, success = arrived).
    steps:           decisions taken until the episode ended.
    max_steps:       the episode limit in decisions (duration x policy_frequency).
    crashed:         the episode ended in a crash.
    vehicle_collisions: collisions with other vehicles (highway-env ends the episode on the first).
    offroad_events:  times the ego left the road (on-road -> off-road transitions).
    on_road_at_end:  the ego is on the road at the last step.
    arrived:         the scenario's goal (destination / exit) was reached.
    route_progress:  furthest progress along the route, in [0, 1] (used where the goal is a route end).
    reached_end:     the episode ended without a crash at its time limit: the env's `arrived` fact of a
                     duration goal (the env truncates every scenario at its duration) — counts as the
                     full duration.
    speeds:          ego speed after each decision [m/s].
    rewards:         reward of each decision (env reward + collision penalty).
    ttc:             time to collision with the vehicle ahead in the ego lane after each decision
                     [s]; math.inf where nothing is ahead or the gap is opening.
    accelerations:   longitudinal ego acceleration at each decision [m/s^2].
    latencies_ms:    wall time of each policy decision [ms].
    expert_counts:   per expert, the number of decisions that selected it (empty for dense/no MoE).
    dt:              time between decisions [s] (1 / policy_frequency).
    """

    scenario: str
    seed: int
    goal_kind: str
    steps: int
    max_steps: int
    crashed: bool
    vehicle_collisions: int
    offroad_events: int
    on_road_at_end: bool
    arrived: bool
    route_progress: float
    reached_end: bool = False
    speeds: list[float] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    ttc: list[float] = field(default_factory=list)
    accelerations: list[float] = field(default_factory=list)
    latencies_ms: list[float] = field(default_factory=list)
    expert_counts: list[int] = field(default_factory=list)
    dt: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["ttc"] = [None if not math.isfinite(x) else x for x in self.ttc]  # JSON has no inf
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeRecord:
        data = dict(data)
        data["ttc"] = [math.inf if x is None else float(x) for x in data.get("ttc", [])]
        return cls(**data)


# ----------------------------------------------------------------------------- per episode


def route_completion(ep: EpisodeRecord) -> float:
    """RC in [0, 1]: route progress where the goal is a route end, else steps survived / limit."""
    if ep.goal_kind != "duration":
        return 1.0 if ep.arrived else min(max(ep.route_progress, 0.0), 1.0)
    if ep.max_steps <= 0:
        raise ValueError(f"episode of {ep.scenario!r} has max_steps={ep.max_steps}; expected > 0")
    if ep.reached_end and not ep.crashed:
        return 1.0
    return min(ep.steps / ep.max_steps, 1.0)


def is_success(ep: EpisodeRecord) -> bool:
    """No crash, on the road at the end, and the goal reached (arrival, else the full duration)."""
    if ep.crashed or not ep.on_road_at_end:
        return False
    if ep.goal_kind != "duration":
        return bool(ep.arrived)
    return ep.steps >= ep.max_steps or ep.reached_end


def driving_score(ep: EpisodeRecord) -> float:
    """DS = RC x 0.60^vehicle_collisions x 0.65^offroad_events (one episode)."""
    return (
        route_completion(ep)
        * VEHICLE_COLLISION_PENALTY ** ep.vehicle_collisions
        * OFFROAD_PENALTY ** ep.offroad_events
    )


def episode_return(ep: EpisodeRecord) -> float:
    return float(sum(ep.rewards))


def episode_mean_speed(ep: EpisodeRecord) -> float:
    return float(sum(ep.speeds) / len(ep.speeds)) if ep.speeds else 0.0


def ttc_violation_share(ep: EpisodeRecord, threshold_s: float = TTC_THRESHOLD_S) -> float:
    """Share of the episode's steps whose time to collision is below `threshold_s`."""
    if not ep.ttc:
        return 0.0
    return sum(1 for x in ep.ttc if x < threshold_s) / len(ep.ttc)


def jerk(accelerations: Sequence[float], dt: float) -> list[float]:
    """Finite-difference jerk [m/s^3] of accelerations sampled every `dt` seconds."""
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    return [(b - a) / dt for a, b in zip(accelerations[:-1], accelerations[1:])]


def episode_mean_abs_jerk(ep: EpisodeRecord) -> float:
    values = jerk(ep.accelerations, ep.dt)
    return float(sum(abs(x) for x in values) / len(values)) if values else 0.0


def offroad_events(on_road: Iterable[bool], start_on_road: bool = True) -> int:
    """Number of on-road -> off-road transitions in a sequence of per-step on-road flags."""
    events, previous = 0, start_on_road
    for flag in on_road:
        if previous and not flag:
            events += 1
        previous = bool(flag)
    return events


def time_to_collision(gap_m: float, ego_speed: float, lead_speed: float) -> float:
    """TTC [s] to a lead vehicle `gap_m` metres ahead (bumper to bumper); inf if not closing."""
    if gap_m <= 0:
        return 0.0
    closing = ego_speed - lead_speed  # [m/s]
    return gap_m / closing if closing > 1e-6 else math.inf


# ----------------------------------------------------------------------------- aggregation


def _ci(interval: tuple[float, float] | None) -> list[float] | None:
    return None if interval is None else [interval[0], interval[1]]


def summarize(episodes: Sequence[EpisodeRecord], expert_names: Sequence[str] | None = None) -> dict[str, Any]:
    """All the metrics over a set of episodes, each with its 95 % interval (`<name>_ci`)."""
    if not episodes:
        raise ValueError("summarize needs at least one episode")
    n = len(episodes)
    out: dict[str, Any] = {"episodes": n}
    crashes = sum(1 for ep in episodes if ep.crashed)
    successes = sum(1 for ep in episodes if is_success(ep))
    out["collision_rate"], out["collision_rate_ci"] = crashes / n, _ci(wilson_interval(crashes, n))
    out["success_rate"], out["success_rate_ci"] = successes / n, _ci(wilson_interval(successes, n))
    per_episode = {
        "route_completion": [route_completion(ep) for ep in episodes],
        "driving_score": [driving_score(ep) for ep in episodes],
        "mean_speed": [episode_mean_speed(ep) for ep in episodes],
        "mean_return": [episode_return(ep) for ep in episodes],
        "ttc_violation_rate": [ttc_violation_share(ep) for ep in episodes],
        "mean_abs_jerk": [episode_mean_abs_jerk(ep) for ep in episodes],
    }
    for name, values in per_episode.items():
        mean, interval = mean_interval(values, bounds=UNIT_BOUNDS if name in UNIT_METRICS else None)
        out[name], out[f"{name}_ci"] = mean, _ci(interval)
    out["vehicle_collisions"] = sum(ep.vehicle_collisions for ep in episodes)
    out["offroad_events"] = sum(ep.offroad_events for ep in episodes)
    out["steps"] = sum(ep.steps for ep in episodes)
    latencies = [x for ep in episodes for x in ep.latencies_ms]
    out["latency_ms"] = {
        "median": percentile(latencies, 50),
        "p10": percentile(latencies, 10),
        "p90": percentile(latencies, 90),
        "decisions": len(latencies),
    }
    out["expert_usage"] = expert_usage(episodes, expert_names)
    return out


def expert_usage(episodes: Sequence[EpisodeRecord], expert_names: Sequence[str] | None = None) -> dict[str, float]:
    """Share of decisions sent to each expert (sums to top-k); empty for policies without routing."""
    counted = [ep for ep in episodes if ep.expert_counts]
    if not counted:
        return {}
    n_experts = max(len(ep.expert_counts) for ep in counted)
    names = list(expert_names) if expert_names is not None else [f"expert_{i}" for i in range(n_experts)]
    if len(names) != n_experts:
        raise ValueError(f"{len(names)} expert names for {n_experts} experts")
    decisions = sum(ep.steps for ep in counted)
    totals = [0] * n_experts
    for ep in counted:
        for i, count in enumerate(ep.expert_counts):
            totals[i] += count
    return {name: (total / decisions if decisions else 0.0) for name, total in zip(names, totals)}


def aggregate(
    episodes: Sequence[EpisodeRecord],
    skill_of: Callable[[str], str] | Mapping[str, str],
    expert_names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Metrics per scenario, per skill group and overall: {"scenarios", "groups", "overall"}."""
    lookup = skill_of.__getitem__ if isinstance(skill_of, Mapping) else skill_of
    by_scenario: dict[str, list[EpisodeRecord]] = {}
    by_group: dict[str, list[EpisodeRecord]] = {}
    for ep in episodes:
        by_scenario.setdefault(ep.scenario, []).append(ep)
        by_group.setdefault(lookup(ep.scenario), []).append(ep)
    return {
        "scenarios": {name: summarize(eps, expert_names) for name, eps in by_scenario.items()},
        "groups": {name: summarize(eps, expert_names) for name, eps in by_group.items()},
        "overall": summarize(episodes, expert_names),
    }


def paired_comparison(a: Sequence[EpisodeRecord], b: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """B minus A on the (scenario, seed) pairs both ran: DS and return differences with CI and sign test."""
    index_a = {(ep.scenario, ep.seed): ep for ep in a}
    pairs = [(index_a[(ep.scenario, ep.seed)], ep) for ep in b if (ep.scenario, ep.seed) in index_a]
    out: dict[str, Any] = {"pairs": len(pairs)}
    for name, fn in (("driving_score", driving_score), ("return", episode_return)):
        diffs = [fn(eb) - fa for fa, eb in ((fn(x), y) for x, y in pairs)]
        mean, interval = mean_interval(diffs)
        out[name] = {"mean_diff": mean, "mean_diff_ci": _ci(interval), **sign_test(diffs)}
    crash_a = sum(1 for x, _ in pairs if x.crashed)
    crash_b = sum(1 for _, y in pairs if y.crashed)
    out["crashes"] = {"a": crash_a, "b": crash_b}
    # collisions: +1 where only B crashed, -1 where only A did (a sign test on the discordant pairs)
    crash_diffs = [float(y.crashed) - float(x.crashed) for x, y in pairs]
    mean, interval = mean_interval(crash_diffs)
    out["collision"] = {"mean_diff": mean, "mean_diff_ci": _ci(interval), **sign_test(crash_diffs)}
    return out


def aggregate_policy(episodes: Sequence[EpisodeRecord],
                     skill_of: Callable[[str], str] | Mapping[str, str]) -> dict[str, Any]:
    """`aggregate` of one policy's episodes, its experts named from the router width its records
    show (none for a policy without a router)."""
    n_experts = max((len(r.expert_counts) for r in episodes), default=0)
    return aggregate(episodes, skill_of, expert_names_for(n_experts) if n_experts else None)


def expert_names_for(n_experts: int) -> list[str]:
    """Router-output order names of `n_experts` experts (expertad.config.EXPERT_NAMES when they match)."""
    if n_experts == len(EXPERT_NAMES):
        return list(EXPERT_NAMES)
    return [f"expert_{i}" for i in range(n_experts)]

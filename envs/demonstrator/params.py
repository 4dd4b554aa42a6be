"""Tunable parameters of the rule driver and of the search, and their values per scenario."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


SPEED_CHOICES = ("threshold", "sustainable")  # DriverParams.speed_choice


@dataclass(frozen=True)
class DriverParams:
    """Tunable parameters of the rule driver (units in brackets)."""

    horizon: float = 4.0  # [s] safety-check rollout length
    margin_long0: float = 1.5  # [m] longitudinal clearance required at t=0
    margin_long_rate: float = 0.6  # [m/s] growth of the longitudinal margin with prediction time
    margin_lat0: float = 0.3  # [m] lateral clearance required at t=0
    margin_lat_rate: float = 0.1  # [m/s] growth of the lateral margin
    idm_time_gap: float = 1.5  # [s] IDM desired time headway
    idm_min_gap: float = 10.0  # [m] IDM jam distance (bumper to bumper + length, as highway-env)
    idm_acc: float = 3.0  # [m/s2] IDM maximal acceleration
    idm_dec: float = 5.0  # [m/s2] IDM comfortable deceleration
    faster_threshold: float = 0.3  # [m/s2] IDM acceleration above which FASTER is proposed
    slower_threshold: float = -1.0  # [m/s2] IDM acceleration below which SLOWER is proposed
    mobil_gain: float = 0.4  # [m/s2] MOBIL minimal acceleration gain for a lane change
    mobil_politeness: float = 0.1  # [] MOBIL politeness factor
    max_braking_imposed: float = 2.5  # [m/s2] MOBIL safety criterion for the new follower
    keep_right_bias: float = 0.2  # [m/s2] MOBIL bias toward the right lane (keep-right rule)
    oncoming_horizon: float = 0.0  # [s] extra check horizon against oncoming traffic (two-way)
    crossing_horizon: float = 0.0  # [s] extra check horizon against crossing traffic (junctions)
    exit_lane_bias: float = 0.0  # [m/s2] MOBIL bias toward the exit lane (exit)
    lateral: bool = True  # propose lane changes at all (off in the roundabout: stay in the entry lane)
    sibling_lanes: bool = False  # also predict others on the other lanes of their segment (roundabout)
    look_range: float = 120.0  # [m] vehicles farther than this are ignored
    return_gap: float = 8.0  # [m] two-way: distance ahead of a passed vehicle before pulling back in
    lane_change_time: float = 1.5  # [s] two-way: time to move back into our lane
    oncoming_margin: float = 1.5  # [s] two-way: spare time before meeting oncoming traffic
    forced_margin: float = 0.5  # [s] two-way: the same when staying behind is impossible
    harbour_wait: float = 6.0  # [s] two-way: time a gap between passed vehicles must let us wait in it
    commit_horizon: float = 2.0  # [s] two-way: while overtaking, oncoming traffic is checked this far only
    # "threshold": FASTER whenever IDM toward the top set speed accelerates by > faster_threshold.
    # "sustainable": and only if IDM would still accelerate (>= 0) at the next set speed with the gap
    # to the leader as it is now (RuleDriver._faster_sustainable): no FASTER-SLOWER-FASTER cycling
    # behind a leader whose speed lies between two set speeds. Measured, not adopted: its labels are
    # easier to imitate, its student was not safer (results/smooth_teacher).
    speed_choice: str = "threshold"
    # True: where the ego drives faster than its top set speed, IDM's free road target is its own speed, so
    # IDM does not brake toward the top set speed (IDLE at the top set speed slows the ego down to it by
    # itself). False: IDM brakes (-1.6 m/s2 at 10 m/s against 9) below slower_threshold and asks for SLOWER,
    # a whole set speed lower, which the search overruled at every intersection start, 7 of its 18
    # overrules on seeds 0-4 (results/teacher/overrules). Only intersection's ego starts above its top set
    # speed (10 against 9 m/s), so only there is it set.
    idle_above_top_speed: bool = False
    # [s] > 0: IDM's braking asks for SLOWER only where holding the current set speed would bring the
    # leader within idm_min_gap sooner than this (or it is already within); behind a leader as fast as
    # the set speed, or slowly caught up, IDLE comes first and the safety check decides. 0: IDM alone.
    slower_closing_time: float = 0.0
    # True: another vehicle is predicted along every route it may take from the end of its lane (a
    # junction's turns), not only its planned one, which the student's observation does not show (measured, not the
    # teacher: results/intersection_hold_speed, route_dependence.py)
    route_blind: bool = False

    def __post_init__(self) -> None:
        if self.speed_choice not in SPEED_CHOICES:
            raise ValueError(f"DriverParams.speed_choice={self.speed_choice!r}: expected one of {', '.join(SPEED_CHOICES)}")


SCENARIO_PARAMS: dict[str, DriverParams] = {
    "highway": DriverParams(),
    "highway-dense": DriverParams(),
    "emergency-brake": DriverParams(),
    "merge": DriverParams(),
    "exit": DriverParams(exit_lane_bias=3.0, keep_right_bias=0.0, max_braking_imposed=5.0),
    "two-way": DriverParams(oncoming_horizon=8.0, keep_right_bias=0.5, margin_lat0=0.6),
    "roundabout": DriverParams(horizon=4.0, crossing_horizon=5.0, margin_long0=1.0, margin_long_rate=0.5,
                               sibling_lanes=True),
    # idle_above_top_speed and slower_closing_time: its set speeds are 0 / 4.5 / 9 m/s, so SLOWER halves the
    # speed or stops; IDM asked for it behind leaders the ego was not catching up with, and the search
    # overruled 35 % of its decisions, 19 % with both (seeds 0-19, results/teacher/overrules)
    "intersection": DriverParams(horizon=4.0, crossing_horizon=6.0, margin_long0=1.0, margin_long_rate=0.5,
                                 idle_above_top_speed=True, slower_closing_time=4.0),
}


@dataclass(frozen=True)
class SearchParams:
    """Tunable parameters of the search (envs.demonstrator.search; units in brackets)."""

    depth: int = 3  # [decisions] searched
    beam: int = 1  # plans kept per first action at each depth
    fallback: int = 3  # [decisions] of holding / braking after a plan that must stay crash-free
    tolerance: float = 10.0  # [m] the rule driver's action is kept when this close to the best plan
    goal_bonus: float = 500.0  # [m-equivalent] for reaching the scenario's goal within the plan
    lane_cost: float = 60.0  # [m] per lane change still needed to reach the exit lane (exit)
    # [m] per lane change still needed after each decision of the plan, summed (exit): a plan that
    # changes lanes early is worth more than one that leaves them to its end (which, re-planned every
    # decision, would be put off for ever)
    lane_urgency: float = 0.0


SCENARIO_SEARCH_PARAMS: dict[str, SearchParams] = {
    # The rule driver's action stands unless every plan that starts with it crashes or drives into a
    # dead end (plans of 3 decisions differ in progress by under 100 m): with 10 m the search
    # overruled it at 40 % of the decisions, labels its students could not predict from what they
    # see (53-57 % held-out accuracy); with 1000 m at 1 in 1 500, and no crash in 50 held-out
    # episodes either way (results/teacher/hd_rule_where_safe).
    "highway-dense": SearchParams(tolerance=1000.0),
    "roundabout": SearchParams(),
    # The rule driver's gap acceptance waits longer than it must, and a 13 s episode has no time to
    # spare (~110 m at a 9 m/s top set speed): its action stands only within 3 m of the best plan
    # (10 m elsewhere; results/teacher/intersection_tolerance).
    "intersection": SearchParams(tolerance=3.0),
    # Six lane changes to make, into right lanes slower than the ego's lowest set speed: plans are
    # charged 40 m for every lane change still needed after each of their decisions, so the search
    # changes lanes as soon as it can instead of leaving it to the end of every plan
    # (docs/demonstrator.md, "exit"; results/teacher/exit_urgency).
    "exit": SearchParams(lane_urgency=40.0),
}


def scenario_search_params(scenario_name: str) -> SearchParams:
    """The search's parameters in `scenario_name` (SCENARIO_SEARCH_PARAMS; the defaults elsewhere)."""
    return SCENARIO_SEARCH_PARAMS.get(scenario_name, SearchParams())


def search_params(scenario_name: str) -> dict[str, Any]:
    """`scenario_search_params` as a dict (what a dataset's manifest records for its search-labelled scenarios)."""
    return asdict(scenario_search_params(scenario_name))


# The project's teacher (`make_demonstrator(name, kind="teacher")`, the default of data collection and
# DAgger labelling): the rule driver where it meets the teacher targets on held-out seeds, the search
# (the rule driver overruled by a beam search on simulator copies, envs.demonstrator.search) where it
# does not. docs/demonstrator.md has the measurements behind each choice.
TEACHER_KINDS: dict[str, str] = {
    "highway": "rule",
    "highway-dense": "search",
    "emergency-brake": "rule",
    "merge": "rule",
    "exit": "search",
    "two-way": "rule",
    "roundabout": "search",
    "intersection": "search",
}


def teacher_kind(scenario_name: str) -> str:
    """The demonstrator kind that teaches `scenario_name` (TEACHER_KINDS; "rule" for a scenario not listed)."""
    return TEACHER_KINDS.get(scenario_name, "rule")


def driver_kind(scenario_name: str, kind: str) -> str:
    """The driver that demonstrator `kind` means in `scenario_name`: "teacher" resolved, any other kind as given."""
    return teacher_kind(scenario_name) if kind == "teacher" else kind


def driver_params(scenario_name: str) -> dict[str, Any]:
    """The rule driver's parameters in `scenario_name` as a dict (what a dataset's manifest records:
    every demonstrator kind starts from the rule driver)."""
    return asdict(SCENARIO_PARAMS.get(scenario_name, DriverParams()))


#: How a dataset drove where its manifest does not record a parameter: before manifests recorded the
#: parameters (2026-12-20) `speed_choice` did not exist, every scenario drove as "threshold" does; before
#: `idle_above_top_speed`, `slower_closing_time` and `route_blind` existed (2026-12-21) every scenario
#: drove as False / 0 / False do.
PARAMS_BEFORE_RECORDING: dict[str, Any] = {"speed_choice": "threshold", "idle_above_top_speed": False,
                                           "slower_closing_time": 0.0, "route_blind": False}


#: The search's parameters in every scenario before manifests recorded them (2026-12-21): one set for
#: all. A dataset without `search_params` was labelled with these.
SEARCH_PARAMS_BEFORE_RECORDING: dict[str, Any] = {"depth": 3, "beam": 1, "fallback": 3, "tolerance": 10.0,
                                                  "goal_bonus": 500.0, "lane_cost": 60.0,
                                                  "lane_urgency": 0.0}

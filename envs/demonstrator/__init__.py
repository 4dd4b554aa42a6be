"""Demonstrator drivers that label states with one of the 5 meta-actions.

`make_demonstrator(scenario_name, kind="rule"|"lookahead"|"search"|"teacher", seed=None)` returns an object with
`reset()` and `act(env_unwrapped) -> int`, an index into 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT,
3 FASTER, 4 SLOWER that is always in `env_unwrapped.action_type.get_available_actions()`.

RuleDemonstrator ("rule", the default of make_demonstrator and make_env)
    An IDM/MOBIL-style driver. IDM (Treiber et al. 2000) proposes the longitudinal meta-action
    from the gap and closing speed to the leader of the lane; MOBIL (Kesting et al. 2007) proposes
    lane changes when the IDM acceleration gained in a side lane exceeds a threshold and the new
    follower would not have to brake harder than `max_braking_imposed`. Every candidate then goes
    through a time-to-collision safety check: the ego's own controller (the MDPVehicle dynamics,
    which the driver knows) is rolled out for a few seconds for the candidate followed by a
    fallback (hold, or slow down), the other vehicles are extrapolated along their lanes/routes
    with their current speed and acceleration, and a candidate is only taken if the predicted
    longitudinal and lateral clearances stay above time-growing margins. When no candidate is safe,
    the one whose first predicted conflict is latest (then with the largest clearance) is taken.
    Scenario rules on top: keep right on highways; overtake in `two-way` only when the oncoming
    lane is clear for the whole manoeuvre (a long horizon against oncoming traffic); move right
    toward the exit lane in `exit`; give way (gap acceptance over a longer horizon) at the
    intersection and in the roundabout, where vehicles cross at any heading.

LookaheadDemonstrator ("lookahead", privileged)
    Exhaustive search over short action sequences on deep copies of the simulator (the other
    vehicles react as they really will), scoring crash-free return; the rule driver's choice breaks
    ties and serves as the default continuation. Slower (tens of simulator copies per decision)
    but stronger.

SearchDemonstrator ("search", privileged)
    The rule driver, overruled by a beam search on copies of the simulator (other vehicles react as
    they will) where its action is clearly worse: a crash, a dead end (no hold / brake escape from the
    plan's end), or more than `tolerance` less progress (10 m; 3 m in intersection; envs.demonstrator.search). 0.3-2 s per decision.

"teacher"
    Each scenario's teacher (params.TEACHER_KINDS): the rule driver where it meets the teacher
    targets, the search where it does not (highway-dense, exit, roundabout, intersection). The
    default of data collection, DAgger labelling and the evaluation's demonstrator baseline.

Modules: `params` (DriverParams, SCENARIO_PARAMS, SearchParams, SCENARIO_SEARCH_PARAMS, TEACHER_KINDS),
`prediction` (the other vehicles' and the ego's predicted motion), `rule` (RuleDemonstrator), `lookahead`
(LookaheadDemonstrator), `search` (SearchDemonstrator).

No driver draws random numbers from the simulator's generators, so labelling a state (e.g.
`make_env(..., expert_labels=True)`) never changes the episode that follows.
"""

from __future__ import annotations

from envs.demonstrator.lookahead import LookaheadDemonstrator
from envs.demonstrator.params import (SCENARIO_PARAMS, SCENARIO_SEARCH_PARAMS, TEACHER_KINDS, DriverParams, SearchParams,
                                      driver_kind, teacher_kind)
from envs.demonstrator.rule import RuleDemonstrator
from envs.demonstrator.search import SearchDemonstrator
from envs.scenarios import get_scenario
from expertad.errors import InputError

__all__ = ["make_demonstrator", "RuleDemonstrator", "LookaheadDemonstrator", "SearchDemonstrator", "SearchParams",
           "DriverParams", "SCENARIO_PARAMS", "SCENARIO_SEARCH_PARAMS", "DEMONSTRATOR_KINDS", "TEACHER_KINDS", "teacher_kind",
           "driver_kind"]

DEMONSTRATOR_KINDS = ("rule", "lookahead", "search", "teacher")


def make_demonstrator(scenario_name: str, kind: str = "rule",
                      seed: int | None = None) -> RuleDemonstrator | LookaheadDemonstrator | SearchDemonstrator:
    """The demonstrator for `scenario_name`; `kind` is one of DEMONSTRATOR_KINDS ("rule" by default)."""
    get_scenario(scenario_name)  # InputError naming the valid scenarios
    kind = driver_kind(scenario_name, kind)
    if kind == "rule":
        return RuleDemonstrator(scenario_name, seed=seed)
    if kind == "lookahead":
        return LookaheadDemonstrator(scenario_name, seed=seed)
    if kind == "search":
        return SearchDemonstrator(scenario_name, seed=seed)
    raise InputError(f"unknown demonstrator kind {kind!r}; expected one of {', '.join(DEMONSTRATOR_KINDS)}")

"""How often does a search-labelled scenario's teacher overrule its rule driver, with what, and does it
reach the goal?

    python results/teacher/overrules/measure.py SEEDS [SCENARIOS] [VARIANTS]

SEEDS: "a:b" (a range) or "s1,s2,...". SCENARIOS: comma-separated (default: the four the search labels).
VARIANTS (optional JSON): name -> {"rule": DriverParams fields, "search": SearchParams fields} over the
scenario's SCENARIO_PARAMS / SCENARIO_SEARCH_PARAMS; without it, today's teacher alone. Drives the search
teacher on highway-env's own env and counts the decisions where the search took another action than
the rule driver, and which (rule's action -> teacher's action): such a label is the simulator's choice,
while a student sees only its observation. Success here: the goal reached (exit lane, intersection's
arrival) and no crash; elsewhere (highway-dense, and roundabout, whose arrival test needs the scenario
wrapper) the end without a crash.
"""
import collections, dataclasses, json, sys, time
from envs.make import make_raw_env
from envs.demonstrator import SearchDemonstrator
from envs.demonstrator.params import SCENARIO_PARAMS, scenario_search_params
from envs.demonstrator.rule import RuleDemonstrator
from envs.scenarios import get_scenario
from envs.simulator import in_exit_lane
from expertad.contract import Action

spec = sys.argv[1]
seeds = [int(s) for s in spec.split(",")] if "," in spec else range(*map(int, spec.split(":")))
scenarios = sys.argv[2].split(",") if len(sys.argv) > 2 else ["highway-dense", "exit", "roundabout", "intersection"]
variants = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {"teacher": {}}


def goal_reached(scen: str, uw) -> bool:
    kind = get_scenario(scen).goal_kind
    if kind == "exit":
        return in_exit_lane(uw)
    if kind == "arrival" and hasattr(uw, "has_arrived"):  # intersection-v0
        return bool(uw.has_arrived(uw.vehicle))
    return True  # drive on, or roundabout (its arrival test needs the scenario wrapper): the end without a crash


for scen in scenarios:
    for name, v in variants.items():
        t0 = time.time(); decisions = overruled = crashes = successes = 0; pairs = collections.Counter(); fails = []
        for seed in seeds:
            env = make_raw_env(scen); env.reset(seed=seed); uw = env.unwrapped
            demo = SearchDemonstrator(scen, seed=seed,
                                      params=dataclasses.replace(scenario_search_params(scen), **v.get("search", {})))
            demo.rule = RuleDemonstrator(scen, seed=seed, params=dataclasses.replace(SCENARIO_PARAMS[scen], **v.get("rule", {})))
            demo.reset(); done = False; reached = False
            while not done:
                before = demo.overruled
                action = demo.act(uw)
                if demo.overruled > before:
                    pairs[(Action(int(demo.rule_action)).name, Action(int(action)).name)] += 1
                _, _r, term, trunc, _info = env.step(action)
                reached = reached or goal_reached(scen, uw)
                done = term or trunc
            crashed = bool(uw.vehicle.crashed)
            crashes += int(crashed); successes += int(reached and not crashed)
            if crashed or not reached:
                fails.append(seed)
            decisions += demo.decisions; overruled += demo.overruled
            env.close()
        top = ", ".join(f"{a}->{b} {n}" for (a, b), n in pairs.most_common(6))
        print(f"{scen} {name}{' ' + json.dumps(v) if v else ''}: success {successes} / {len(seeds)}, crashes {crashes} "
              f"(failed: {fails}); overruled {overruled} / {decisions} decisions "
              f"({100 * overruled / max(decisions, 1):.1f} %), {time.time() - t0:.0f} s; {top}", flush=True)

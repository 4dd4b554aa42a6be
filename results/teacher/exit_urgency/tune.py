"""The search teacher with other parameters on tuning seeds (success / crash counts, failing seeds):

    python results/teacher/exit_urgency/tune.py exit 0:40 '{"u40": {"search": {"lane_urgency": 40}}}'

SEEDS: "a:b" (a range) or "s1,s2,..."; VARIANTS: name -> {"search": SearchParams fields, "rule": DriverParams fields}.
A variant's search starts from `SearchParams()` (the search before 2026-12-21, as in the tables), not from
the scenario's SCENARIO_SEARCH_PARAMS; its rule driver from the scenario's SCENARIO_PARAMS. Success here is
"goal reached, no crash" (the evaluation also asks the ego to be on the road at the end).
"""
import dataclasses, json, sys, time
from envs.make import make_raw_env
from envs.demonstrator import SearchDemonstrator, SearchParams, SCENARIO_PARAMS
from envs.demonstrator.rule import RuleDemonstrator
from envs.simulator import in_exit_lane

scen = sys.argv[1]
seeds = [int(s) for s in sys.argv[2].split(",")] if "," in sys.argv[2] else range(*map(int, sys.argv[2].split(":")))
variants = json.loads(sys.argv[3])
for name, v in variants.items():
    t0 = time.time(); res = []
    for seed in seeds:
        env = make_raw_env(scen); env.reset(seed=seed); uw = env.unwrapped
        demo = SearchDemonstrator(scen, seed=seed, params=SearchParams(**v.get("search", {})))
        demo.rule = RuleDemonstrator(scen, seed=seed, params=dataclasses.replace(SCENARIO_PARAMS[scen], **v.get("rule", {})))
        demo.reset(); done = False; arrived = False
        while not done:
            a = demo.act(uw)
            _, r, term, trunc, info = env.step(a)
            arrived = arrived or (in_exit_lane(uw) if scen == "exit" else bool(uw.has_arrived(uw.vehicle)))
            done = term or trunc
        ok = arrived and not uw.vehicle.crashed
        res.append((seed, int(ok), int(uw.vehicle.crashed)))
    print(name, "success", sum(r[1] for r in res), "/", len(res), "crash", sum(r[2] for r in res),
          "fails", [r[0] for r in res if not r[1]], f"{time.time()-t0:.0f}s", flush=True)

"""The highway-dense search teacher with other tolerances on tuning seeds: crashes, the share of
decisions where the search overrules the rule driver, and the mean speed.

    python results/teacher/hd_rule_where_safe/tune.py 5000:5020 '{"t10": {"tolerance": 10}, "t1000": {"tolerance": 1000}}' \
        ['{"lanes_count": 3}']

SEEDS: "a:b" (a range) or "s1,s2,..."; VARIANTS: name -> SearchParams fields over highway-dense's
SCENARIO_SEARCH_PARAMS; OVERRIDES (optional): highway-env config keys over the scenario's
(envs.make.scenario_config, validated there). highway-dense has no goal: an episode succeeds when it ends without a crash.
A tolerance of 1000 m keeps the rule driver's action unless every plan that starts with it crashes or
drives into a dead end (plan values: crash -1e4, dead end -5e3; progress differs by < 100 m).
"""
import dataclasses, json, statistics, sys, time
from envs.make import make_raw_env
from envs.demonstrator import SearchDemonstrator
from envs.demonstrator.params import scenario_search_params

scen = "highway-dense"
seeds = [int(s) for s in sys.argv[1].split(",")] if "," in sys.argv[1] else range(*map(int, sys.argv[1].split(":")))
variants = json.loads(sys.argv[2])
overrides = json.loads(sys.argv[3]) if len(sys.argv) > 3 else None
for name, v in variants.items():
    t0 = time.time(); crashes, fails, speeds, decisions, overruled = 0, [], [], 0, 0
    for seed in seeds:
        env = make_raw_env(scen, overrides); env.reset(seed=seed); uw = env.unwrapped
        demo = SearchDemonstrator(scen, seed=seed, params=dataclasses.replace(scenario_search_params(scen), **v))
        demo.reset(); done = False
        while not done:
            _, _r, term, trunc, _info = env.step(demo.act(uw))
            speeds.append(float(uw.vehicle.speed))
            done = term or trunc
        crashes += int(uw.vehicle.crashed)
        if uw.vehicle.crashed:
            fails.append(seed)
        decisions += demo.decisions; overruled += demo.overruled
        env.close()
    print(f"{name}{' ' + json.dumps(overrides) if overrides else ''}: crashes {crashes} / {len(seeds)} {fails}, overruled {overruled} / {decisions} decisions "
          f"({100 * overruled / max(decisions, 1):.1f} %), mean speed {statistics.mean(speeds):.1f} m/s, "
          f"{time.time() - t0:.0f} s", flush=True)

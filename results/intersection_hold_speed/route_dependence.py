"""How much of the intersection rule driver's choice rests on the other vehicles' routes, which the student
cannot see?

    python results/intersection_hold_speed/route_dependence.py SEEDS(a:b) [RESAMPLES]

The rule driver (today's intersection parameters) drives each episode. At every decision its action is
computed as usual (it extrapolates every vehicle along its planned route: turn left, go straight, turn
right), then again with every other vehicle's destination drawn anew among the exits other than its own
origin (RESAMPLES times, default 3; the routes are put back after each). A decision whose action changes
under some other routes is one the observation alone does not determine.
"""
import collections, sys
import numpy as np
from envs.make import make_raw_env
from envs.demonstrator import RuleDemonstrator
from envs.demonstrator.rule import nothing_to_decide
from expertad.contract import Action

seeds = range(*map(int, sys.argv[1].split(":")))
resamples = int(sys.argv[2]) if len(sys.argv) > 2 else 3
rng = np.random.default_rng(0)
decisions = changed = 0
pairs = collections.Counter()
by_true = collections.Counter(); changed_by_true = collections.Counter()
for seed in seeds:
    env = make_raw_env("intersection"); env.reset(seed=seed); uw = env.unwrapped
    rule = RuleDemonstrator("intersection", seed=seed); rule.reset(); done = False
    while not done:
        if nothing_to_decide(uw) is None:
            state = rule._rng.get_state()
            others = [v for v in uw.road.vehicles if v is not uw.vehicle and getattr(v, "route", None)]
            saved = [list(v.route) for v in others]
            alts = set()
            for _ in range(resamples):
                for v in others:
                    origin = v.route[0][0]  # "o<k>" or a junction / exit node once under way
                    if origin.startswith("o") and len(origin) == 2:
                        choices = [f"o{k}" for k in range(4) if f"o{k}" != origin]
                        v.plan_route_to(str(rng.choice(choices)))
                rule._rng.set_state(state)
                alts.add(int(rule.act(uw)))
                for v, r in zip(others, saved):
                    v.route = list(r)
            rule._rng.set_state(state)
            action = int(rule.act(uw))
            decisions += 1; by_true[Action(action).name] += 1
            others_alts = alts - {action}
            if others_alts:
                changed += 1; changed_by_true[Action(action).name] += 1
                for a in others_alts:
                    pairs[(Action(action).name, Action(a).name)] += 1
        else:
            action = nothing_to_decide(uw)
        _, _r, term, trunc, _ = env.step(action); done = term or trunc
    env.close()
print(f"seeds {seeds.start}-{seeds.stop - 1}, {resamples} route draws per decision: {changed} / {decisions} decisions "
      f"({100 * changed / max(decisions, 1):.1f} %) change under other routes")
print("per true action (changed / all):", {k: f"{changed_by_true[k]} / {n}" for k, n in by_true.items()})
print("true -> other:", dict(pairs.most_common()))

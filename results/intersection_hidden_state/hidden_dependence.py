"""How much of the intersection *teacher's* choice rests on simulator state the student cannot see?

    python results/intersection_hidden_state/hidden_dependence.py SEEDS(a:b) [DRAWS]

The teacher (make_demonstrator("intersection", "teacher"): the rule driver, overruled by a beam search on
copies of the simulator) drives each episode. At every decision its action is computed as usual, then

- again on the same state (a control: the teacher is deterministic given the state, so this must agree);
- with every other vehicle's IDM exponent DELTA drawn anew from highway-env's DELTA_RANGE (DRAWS times,
  default 2), the one IDM parameter intersection-v0 randomises per vehicle (`randomize_behavior`), which the
  search's copies of the simulator inherit and no observation shows;
- with every other vehicle's destination drawn anew among the exits other than its origin (DRAWS times),
  as results/intersection_hold_speed/route_dependence.py did for the rule driver alone;
- with another seed for the search's copies of the simulator (DRAWS seeds): the copies spawn the vehicles
  that enter later from a generator of their own (envs.demonstrator.prediction.fork_simulator), so the
  label of a state can depend on which future arrivals the search happened to imagine.

Everything changed is put back after each draw, and the teacher's generators are reset to their state
before the decision, so the episode that follows is the teacher's own. A decision whose action changes
under a draw is one the observation alone does not determine.
"""
import collections
import sys
import time

import numpy as np

from envs.demonstrator import make_demonstrator
from envs.demonstrator.rule import nothing_to_decide
from envs.make import make_raw_env
from expertad.contract import Action

seeds = range(*map(int, sys.argv[1].split(":")))
draws = int(sys.argv[2]) if len(sys.argv) > 2 else 2
rng = np.random.default_rng(0)
count = collections.Counter()  # decisions, and changed decisions per hidden factor
by_action = collections.Counter()
FACTORS = ("delta", "routes", "fork_seed")
changed_by_action = {k: collections.Counter() for k in ("control",) + FACTORS}
pairs = {k: collections.Counter() for k in FACTORS}
t_start = time.time()


def others_of(uw):
    return [v for v in uw.road.vehicles if v is not uw.vehicle]


def redraw_delta(uw):
    saved = []
    for v in others_of(uw):
        if hasattr(v, "DELTA_RANGE"):
            saved.append((v, v.DELTA))
            v.DELTA = float(rng.uniform(*v.DELTA_RANGE))
    return lambda: [setattr(v, "DELTA", d) for v, d in saved]


def redraw_routes(uw):
    saved = []
    for v in others_of(uw):
        route = getattr(v, "route", None)
        if route:
            saved.append((v, list(route)))
            origin = route[0][0]  # "o<k>" while on its approach; a junction / exit node once under way
            if origin.startswith("o") and len(origin) == 2:
                v.plan_route_to(str(rng.choice([f"o{k}" for k in range(4) if f"o{k}" != origin])))

    def restore():
        for v, r in saved:
            v.route = list(r)
    return restore


def redraw_fork_seed(teacher):
    def redraw(_uw):
        own = teacher.seed
        teacher.seed = int(rng.integers(10**6, 2 * 10**6))
        return lambda: setattr(teacher, "seed", own)
    return redraw


for seed in seeds:
    env = make_raw_env("intersection")
    env.reset(seed=seed)
    uw = env.unwrapped
    teacher = make_demonstrator("intersection", kind="teacher", seed=seed)
    teacher.reset()
    done = False
    while not done:
        if nothing_to_decide(uw) is None:
            state = teacher.rule._rng.get_state()

            def act():
                teacher.rule._rng.set_state(state)
                return int(teacher.act(uw))

            action = act()
            name = Action(action).name
            count["decisions"] += 1
            by_action[name] += 1
            if act() != action:
                count["control"] += 1
                changed_by_action["control"][name] += 1
            for factor, redraw in (("delta", redraw_delta), ("routes", redraw_routes),
                                   ("fork_seed", redraw_fork_seed(teacher))):
                alts = set()
                for _ in range(draws):
                    restore = redraw(uw)
                    alts.add(act())
                    restore()
                if alts - {action}:
                    count[factor] += 1
                    changed_by_action[factor][name] += 1
                    for a in alts - {action}:
                        pairs[factor][(name, Action(a).name)] += 1
            teacher.rule._rng.set_state(state)
            action = int(teacher.act(uw))  # the teacher's own decision, with its generators as they were
        else:
            action = nothing_to_decide(uw)
        _, _r, term, trunc, _ = env.step(action)
        done = term or trunc
    env.close()
    print(f"seed {seed}: {count['decisions']} decisions so far, {time.time() - t_start:.0f} s", flush=True)

n = max(count["decisions"], 1)
print(f"\nseeds {seeds.start}-{seeds.stop - 1}, teacher (search), {draws} draws per decision and factor, "
      f"{time.time() - t_start:.0f} s")
print(f"decisions: {count['decisions']}  per action: {dict(by_action)}")
for factor, label in (("control", "same state again (control)"), ("delta", "other vehicles' IDM DELTA redrawn"),
                      ("routes", "other vehicles' routes redrawn"),
                      ("fork_seed", "another seed for the search's simulator copies")):
    per = {k: f"{changed_by_action[factor][k]} / {m}" for k, m in by_action.items()}
    print(f"{label}: {count[factor]} / {n} changed ({100 * count[factor] / n:.1f} %); per action {per}")
    if factor in pairs:
        print(f"    teacher -> other: {dict(pairs[factor].most_common())}")

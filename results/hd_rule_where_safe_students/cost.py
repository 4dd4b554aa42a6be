"""Cost per decision of the highway-dense teacher with and without the early accept, on the same states.

    python results/hd_rule_where_safe_students/cost.py [EPISODES] [FIRST_SEED]

Drives EPISODES episodes (default 3, seeds from FIRST_SEED = 1000) with the teacher; at every decision
times `act` (the rule driver's first action searched first, the others only if a plan could beat it by
more than the tolerance) and, on the same state, the full search (`search`: every first action), and
checks that the full search would have decided the same. Prints the medians and their ratio.
"""
import statistics, sys, time
from envs.make import make_raw_env
from envs.demonstrator import SearchDemonstrator

episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 3
first = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
scen = "highway-dense"
early, full, same = [], [], 0
for seed in range(first, first + episodes):
    env = make_raw_env(scen); env.reset(seed=seed); u = env.unwrapped
    demo = SearchDemonstrator(scen, seed=seed)
    reference = SearchDemonstrator(scen, seed=seed)  # its own rule driver, called alike
    done = False
    while not done:
        t0 = time.perf_counter(); action = demo.act(u); t1 = time.perf_counter()
        default = int(reference.rule.act(u)); values = reference.search(u); t2 = time.perf_counter()
        early.append(t1 - t0); full.append(t2 - t1)
        same += int(action == reference.decide(default, values)[0])
        _o, _r, term, trunc, _i = env.step(action)
        done = term or trunc
    env.close()
n = len(early)
print(f"{scen}: {n} decisions over {episodes} episodes (seeds {first}-{first + episodes - 1}); "
      f"same decision as the full search at {same} / {n}")
print(f"median per decision: early accept {1e3 * statistics.median(early):.0f} ms, full search "
      f"{1e3 * statistics.median(full):.0f} ms, ratio {statistics.median(full) / statistics.median(early):.2f}x; "
      f"accepted early at {demo.accepted_early} of the last episode's {demo.decisions} decisions")

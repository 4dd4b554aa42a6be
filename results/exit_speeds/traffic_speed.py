"""Speeds of the vehicles within 60 m of the ego (not crashed) while the rule driver drives, seeds 5000-5005:

    python results/exit_speeds/traffic_speed.py exit
"""
import sys
import numpy as np
from envs.make import make_raw_env
from envs.demonstrator import make_demonstrator

scenario = sys.argv[1] if len(sys.argv) > 1 else "exit"
speeds = []
for seed in range(5000, 5006):
    env = make_raw_env(scenario)
    env.reset(seed=seed)
    u = env.unwrapped
    demo = make_demonstrator(scenario, kind="rule", seed=seed)
    demo.reset()
    for t in range(18):
        _, _, term, trunc, _ = env.step(demo.act(u))
        ego = u.vehicle
        speeds += [v.speed for v in u.road.vehicles if v is not ego and not v.crashed and np.linalg.norm(v.position - ego.position) < 60]
        if term or trunc:
            break
s = np.array(speeds)
print(scenario, "n", len(s), "median %.1f p10 %.1f p25 %.1f p90 %.1f" % tuple(np.percentile(s, [50, 10, 25, 90])))

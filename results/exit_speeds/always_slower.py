"""Crash rate of a policy that answers SLOWER at every step (keeps its lane), per set-speed list:

    python results/exit_speeds/always_slower.py exit '[null, [0,6,12,18,24,30]]' 20
"""
import json
import sys
from envs.make import make_raw_env

scenario = sys.argv[1]
for speeds in json.loads(sys.argv[2]):
    crashes, n = 0, int(sys.argv[3]) if len(sys.argv) > 3 else 10
    for seed in range(5000, 5000 + n):
        over = {} if speeds is None else {"action": {"target_speeds": speeds}}
        env = make_raw_env(scenario, over)
        env.reset(seed=seed)
        u = env.unwrapped
        while True:
            _, _, term, trunc, _ = env.step(4)  # SLOWER
            if u.vehicle.crashed:
                crashes += 1
                break
            if term or trunc or u.time >= u.config["duration"]:
                break
    print(scenario, speeds, f"crashes {crashes}/{n}", flush=True)

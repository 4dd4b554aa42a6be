"""exit: a driver that brakes (SLOWER) until within 2 m/s of its lowest set speed, then asks for LANE_RIGHT
at every step; crash / exit rates per set-speed list, and the speeds of the traffic per lane at reset.

    python results/exit_speeds/right_slow.py '[null, [6,12,18,24,30], [0,6,12,18,24,30]]' 20
"""
import sys, json
import numpy as np
from envs.make import make_raw_env
from envs.simulator import in_exit_lane

n = int(sys.argv[2]) if len(sys.argv) > 2 else 10
for speeds in json.loads(sys.argv[1]):
    crashes = exits = 0
    per_lane = {}
    for seed in range(5000, 5000 + n):
        over = {} if speeds is None else {"action": {"target_speeds": speeds}}
        env = make_raw_env("exit", over)
        env.reset(seed=seed)
        u = env.unwrapped
        for v in u.road.vehicles[1:]:
            per_lane.setdefault(v.lane_index[2], []).append(v.speed)
        while True:
            ego = u.vehicle
            a = 2 if ego.speed < ego.target_speeds[0] + 2 else 4
            _, _, term, trunc, _ = env.step(a)
            if u.vehicle.crashed:
                crashes += 1
                break
            if term or trunc or u.time >= u.config["duration"]:
                break
        exits += bool(in_exit_lane(u)) if not u.vehicle.crashed else 0
    print(speeds, f"crashes {crashes}/{n} in exit lane at the end {exits}/{n}", flush=True)
print({k: (len(v), round(float(np.median(v)), 1)) for k, v in sorted(per_lane.items())})

"""The teacher's episodes on tuning seeds, traced: per decision (t, lane_index, x, y, speed, action).

    python results/teacher/exit_urgency/diag.py exit 0 40     # writes diag_exit_0_40.json here
"""
import json, sys, time
from envs.make import make_raw_env
from envs.demonstrator import make_demonstrator
from envs.simulator import in_exit_lane

scen, lo, hi = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
out = []
for seed in range(lo, hi):
    env = make_raw_env(scen)
    env.reset(seed=seed)
    uw = env.unwrapped
    demo = make_demonstrator(scen, kind="teacher", seed=seed)
    demo.reset()
    trace, done, t0 = [], False, time.time()
    arrived = False
    while not done:
        a = demo.act(uw)
        _, r, term, trunc, info = env.step(a)
        v = uw.vehicle
        if scen == "exit":
            arrived = arrived or in_exit_lane(uw)
        else:
            arrived = arrived or bool(uw.has_arrived(v))
        trace.append((round(float(uw.time), 1), list(map(str, v.lane_index)), round(float(v.position[0]), 1),
                      round(float(v.position[1]), 1), round(float(v.speed), 1), int(a)))
        done = term or trunc
    rec = dict(seed=seed, crashed=bool(uw.vehicle.crashed), arrived=arrived, wall=round(time.time() - t0, 1), trace=trace)
    out.append(rec)
    print(seed, rec["crashed"], arrived, rec["wall"], trace[-1], flush=True)
json.dump(out, open(f"diag_{scen}_{lo}_{hi}.json", "w"))

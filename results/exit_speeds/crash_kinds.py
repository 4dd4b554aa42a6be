"""Where a student crashes: per episode, the crash step, the student's last actions, the teacher's label
at those states (it rides along), and the vehicle hit (lane, longitudinal gap, speeds).

    PYTHONPATH=<worktree of the definition> python results/exit_speeds/crash_kinds.py CHECKPOINT exit 10 1000 rule

Columns of the last five decisions: student action / label @ ego lane, speed [m/s]. The other vehicle's
speed is read after the crash step, in which highway-env already brakes crashed vehicles: a lower bound."""
import sys

import numpy as np
import torch

from envs import make_env
from policies import load_policy

A = "L I R F S".split()


def main(checkpoint, scenario="exit", n=8, seed0=1000, demo="teacher"):
    torch.set_num_threads(1)
    agree = total = 0
    kinds = {}
    for seed in range(int(seed0), int(seed0) + int(n)):
        env = make_env(scenario, seed=seed, expert_labels=True, demonstrator=demo)
        actor = load_policy(checkpoint, env)[0]
        td = env.reset()
        hist = []
        while True:
            with torch.no_grad():
                a = int(actor[0](td.clone())["logits"].argmax(-1))
            lab = int(td["expert_action"])
            u = env.base_env._env.unwrapped
            ego = u.vehicle
            hist.append((A[a], A[lab], ego.lane_index[2], round(float(ego.speed), 1)))
            agree += a == lab
            total += 1
            td["action"] = torch.tensor(a)
            td = env.step(td)
            if td["next", "done"].item():
                break
            td = env.step_mdp(td)
        u = env.base_env._env.unwrapped
        ego = u.vehicle
        line = f"seed {seed}: steps {len(hist)} crashed {ego.crashed} " + " ".join(f"{s}/{t}@{l},{v}" for s, t, l, v in hist[-5:])
        if ego.crashed:
            others = [v for v in u.road.vehicles if v is not ego and v.crashed]
            if others:
                o = min(others, key=lambda v: np.linalg.norm(v.position - ego.position))
                lane = u.road.network.get_lane(ego.lane_index)
                s_e, _ = lane.local_coordinates(ego.position)
                s_o, lat_o = lane.local_coordinates(o.position)
                kind = "rear-end (ego behind)" if s_o > s_e and o.lane_index == ego.lane_index else \
                    "hit from behind" if s_o < s_e and o.lane_index == ego.lane_index else "other lane / side"
                kinds[kind] = kinds.get(kind, 0) + 1
                line += f" | hit {kind}: dx {s_o - s_e:.1f} m lat {lat_o:.1f} ego lane {ego.lane_index} other {o.lane_index} v_o {o.speed:.1f}"
        print(line, flush=True)
    print(f"agreement {agree / total:.3f} over {total}; crash kinds {kinds}")


if __name__ == "__main__":
    main(*sys.argv[1:])

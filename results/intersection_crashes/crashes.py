"""Which decision dooms an intersection student's crash episode, and what it was (issue 13).

    python results/intersection_crashes/crashes.py CHECKPOINT [FIRST_SEED:LAST_SEED] [MAX_BACK] > OUT.txt

1. The student drives each test episode (deterministic actions, the env with the checkpoint's observation);
   the teacher (search demonstrator) labels every state it visits, without acting.
2. For every crash episode with T decisions, the same episode is replayed: the student's own first
   T - k actions, then the teacher drives from there to the episode's end, for k = 1, 2, ... MAX_BACK
   (default 6). The first k whose take-over reaches no crash names the *decisive* decision t* = T - k:
   the latest state from which the teacher still drives out safely. The student's action there, the
   teacher's, the ego's speed and its distance to the centre of the intersection are printed, with the
   vehicle hit in the original episode (crossing from the left / right, oncoming, same direction).
   highway-env's episode is a function of the seed and the actions (the teacher labels on simulator copies
   with its own generator, envs/demonstrator/search.py), so the replayed prefix is the original; the
   script checks it (the ego's position at t* equal to 1e-9).

Output: one line per episode, then the counts. Wall time about 1 s per teacher decision on one core.
"""
from __future__ import annotations

import math
import sys
from collections import Counter

import numpy as np
import torch

from envs import make_env
from envs.demonstrator import make_demonstrator
from trainers.evaluation.rollout import checkpoint_obs_config, load_checkpoint_policy

SCENARIO = "intersection"
A = "L I R F S".split()  # LANE_LEFT IDLE LANE_RIGHT FASTER SLOWER


def unwrapped(env):
    return env.base_env._env.unwrapped


def student_action(actor, td) -> int:
    with torch.no_grad():
        return int(actor[0](td.clone())["logits"].argmax(-1))


def drive(seed: int, obs_config, actor, prefix: list[int] | None = None, label: bool = False):
    """One episode. prefix None: the student drives (label: the teacher labels every state); else the
    student's `prefix` actions, then the teacher. Returns (actions, labels, states, crashed, env)."""
    env = make_env(SCENARIO, seed=seed, obs_config=obs_config)
    teacher = make_demonstrator(SCENARIO, kind="teacher", seed=seed)
    teacher.reset()
    td = env.reset()
    actions, labels, states = [], [], []
    while True:
        u = unwrapped(env)
        ego = u.vehicle
        states.append((ego.position.copy(), float(ego.speed), float(np.linalg.norm(ego.position))))
        if prefix is None:
            a = student_action(actor, td)
            labels.append(int(teacher.act(u)) if label else -1)
        elif len(actions) < len(prefix):
            a = prefix[len(actions)]
        else:
            a = int(teacher.act(u))
        actions.append(a)
        td["action"] = torch.tensor(a)
        td = env.step(td)
        if td["next", "done"].item():
            break
        td = env.step_mdp(td)
    crashed = bool(unwrapped(env).vehicle.crashed)
    return actions, labels, states, crashed, env


def hit_kind(env) -> str:
    """The crashed vehicle nearest the ego, by its heading relative to the ego's."""
    u = unwrapped(env)
    ego = u.vehicle
    others = [v for v in u.road.vehicles if v is not ego and v.crashed]
    if not others:
        return "no other vehicle crashed"
    o = min(others, key=lambda v: np.linalg.norm(v.position - ego.position))
    rel = (o.heading - ego.heading + math.pi) % (2 * math.pi) - math.pi  # (-pi, pi]
    if abs(rel) < math.radians(30):
        d = o.position - ego.position
        ahead = d[0] * math.cos(ego.heading) + d[1] * math.sin(ego.heading) > 0
        return "same direction, ego behind" if ahead else "same direction, ego ahead"
    if abs(rel) > math.radians(150):
        return "oncoming"
    return "crossing from the right" if rel > 0 else "crossing from the left"


def main(checkpoint: str, seeds: str = "1000:1049", max_back: str = "6") -> None:
    torch.set_num_threads(1)
    first, last = (int(s) for s in seeds.split(":"))
    obs_config = checkpoint_obs_config(checkpoint)
    probe = make_env(SCENARIO, seed=0, obs_config=obs_config)
    actor, _meta = load_checkpoint_policy(checkpoint, probe)
    probe.close()
    agree = total = 0
    decisive = Counter()
    kinds = Counter()
    crashes = saved = 0
    for seed in range(first, last + 1):
        actions, labels, states, crashed, env = drive(seed, obs_config, actor, label=True)
        agree += sum(a == b for a, b in zip(actions, labels))
        total += len(actions)
        seq = "".join(A[a] for a in actions)
        lab = "".join(A[b] for b in labels)
        if not crashed:
            print(f"seed {seed}: no crash, {len(actions)} decisions, student {seq} teacher {lab}", flush=True)
            continue
        crashes += 1
        kind = hit_kind(env)
        kinds[kind] += 1
        found = None
        for k in range(1, min(int(max_back), len(actions)) + 1):
            t = len(actions) - k
            _a, _l, states2, crashed2, _env = drive(seed, obs_config, actor, prefix=actions[:t])
            if np.abs(states2[t][0] - states[t][0]).max() > 1e-9:
                raise RuntimeError(f"seed {seed}: the replayed prefix left the original episode at decision {t}")
            if not crashed2:
                found = t
                break
        if found is None:
            line = f"not saved by a take-over in the last {max_back} decisions"
            decisive["not saved"] += 1
        else:
            saved += 1
            pos, speed, dist = states[found]
            pair = f"{A[actions[found]]}/{A[labels[found]]}"
            decisive[pair] += 1
            line = (f"decisive decision {found + 1} of {len(actions)}: student/teacher {pair}, "
                    f"speed {speed:.1f} m/s, {dist:.1f} m from the centre")
        print(f"seed {seed}: CRASH ({kind}) {line}; student {seq} teacher {lab}", flush=True)
    print(f"\nagreement with the teacher: {agree / total:.3f} over {total} decisions")
    print(f"crashes {crashes} of {last - first + 1}; saved by a take-over within {max_back} decisions: {saved}")
    print(f"vehicle hit: {dict(kinds)}")
    print(f"decisive decision (student/teacher): {dict(decisive)}")


if __name__ == "__main__":
    main(*sys.argv[1:])

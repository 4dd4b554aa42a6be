"""What the turn intent costs per env step: make_env with and without `agent_intent`, the same scenario, seed
and fixed action sequence, stepped in turns (A, B, A, B, ...: the machine's noise falls on both), median of
the per-round times. Prints ms per step and the ratio.

    python results/intersection_intent/intent_cost.py --steps 100 --rounds 5
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from envs import make_env
from envs.observation import ObservationConfig
from expertad.contract import Action


def run_steps(env, steps: int) -> float:
    td = env.reset()
    t0 = time.perf_counter()
    for i in range(steps):
        td = env.step(td.set("action", torch.tensor(Action.IDLE if i % 3 else Action.SLOWER)))["next"]
        if td["done"].any():
            td = env.reset()
    return (time.perf_counter() - t0) / steps * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", default="intersection,highway-dense,roundabout")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print("scenario          plain [ms/step]  intent [ms/step]  ratio")
    for name in args.scenarios.split(","):
        envs = {False: make_env(name, seed=7), True: make_env(name, seed=7, obs_config=ObservationConfig(agent_intent=True))}
        times = {False: [], True: []}
        for _ in range(args.rounds):
            for intent in (False, True):
                times[intent].append(run_steps(envs[intent], args.steps))
        a, b = statistics.median(times[False]), statistics.median(times[True])
        print(f"{name:16s}  {a:15.2f}  {b:16.2f}  {b / a:5.2f}x")


if __name__ == "__main__":
    main()

"""Measure the demonstrators: `python -m envs.demonstrator_eval --episodes 50 --seed 1000`.

Runs each demonstrator closed-loop on the raw highway-env env of each scenario (the same
simulator `make_env` wraps) and prints a markdown table of collision rate, mean speed and
mean return (env reward summed over the episode). Seeds `seed .. seed+episodes-1`; the drivers
were tuned on seeds 0..49, so report on disjoint seeds (the default 1000..).

The emergency-brake scenario's braking event is applied by `envs.lead_brake` (shared with
`make_env`) when that is available, else by the local emulation below (the nearest vehicle
ahead in the ego's lane brakes at the IDM maximum deceleration at a random moment).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from envs.demonstrator import make_demonstrator
from envs.scenarios import SCENARIOS, get_scenario


def make_raw_env(name: str) -> Any:
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the env ids)

    sc = get_scenario(name)
    return gym.make(sc.env_id, config=sc.full_config())


class LeadBrakeEmulation:
    """A vehicle ahead of the ego in its lane brakes to a stop at a random moment [s]."""

    def __init__(self, rng: np.random.Generator, window: tuple[float, float] = (3.0, 10.0), ahead: float = 60.0):
        self.brake_time = float(rng.uniform(*window))
        self.ahead = ahead
        self.braking: Any = None

    def step(self, env: Any) -> None:
        if self.braking is not None:
            self.braking.target_speed = 0.0
            return
        if env.time < self.brake_time:
            return
        ego = env.vehicle
        front, _ = env.road.neighbour_vehicles(ego, ego.lane_index)
        if front is not None and np.linalg.norm(front.position - ego.position) < self.ahead:
            front.target_speed = 0.0
            if hasattr(front, "enable_lane_change"):
                front.enable_lane_change = False
            self.braking = front


def run_episode(env: Any, demo: Any, seed: int, lead_brake: bool) -> dict[str, float]:
    env.reset(seed=seed)
    demo.reset()
    u = env.unwrapped
    brake = None
    if lead_brake:
        try:
            from envs.events import LeadBrakeEvent  # the event make_env applies
        except ImportError:
            brake = LeadBrakeEmulation(np.random.default_rng(seed))
        else:
            brake = LeadBrakeEvent()
            brake.seed(seed)
            brake.reset(u)
            brake.step = brake.before_step
    total, speeds, crashed, steps = 0.0, [], False, 0
    goal = get_scenario(demo.scenario.name).goal_kind
    goal_x = get_scenario(demo.scenario.name).extra.get("goal_x")
    last_leg = list(u.vehicle.route)[-1] if getattr(u.vehicle, "route", None) else None
    reached = False
    done = False
    while not done:
        if brake is not None:
            brake.step(u)
        a = demo.act(u)
        assert a in u.action_type.get_available_actions(), (a, u.action_type.get_available_actions())
        _, r, term, trunc, info = env.step(a)
        total += float(r)
        speeds.append(float(u.vehicle.speed))
        crashed = crashed or bool(u.vehicle.crashed)
        reached = reached or _goal_reached(u, goal, info, last_leg, goal_x)
        steps += 1
        # the registry's duration ends every scenario (make_env truncates there; merge-v0 / two-way-v0 do not)
        done = term or trunc or u.time >= u.config["duration"]
    success = (not crashed) and (reached or goal == "duration")
    return {"return": total, "speed": float(np.mean(speeds)), "crashed": float(crashed), "steps": steps,
            "success": float(success)}


def _goal_reached(u: Any, goal: str, info: dict, last_leg: Any, goal_x: float | None = None) -> bool:
    """Exit taken (exit), destination reached (arrival), past `goal_x` (pass); duration goals are survival only."""
    if goal == "exit":
        return bool(info.get("is_success", False))
    if goal == "pass":  # merge: past the end of the merge section without crashing
        return bool(not u.vehicle.crashed and u.vehicle.position[0] > goal_x)
    if goal == "arrival":
        if hasattr(u, "has_arrived"):
            return bool(u.has_arrived(u.vehicle))
        lane = u.vehicle.lane_index
        return last_leg is not None and (lane[:2] == tuple(last_leg[:2]) or lane[0] == last_leg[1])
    return False


def evaluate(name: str, kind: str, episodes: int, seed: int) -> dict[str, float]:
    env = make_raw_env(name)
    demo = make_demonstrator(name, kind=kind, seed=seed)
    sc = get_scenario(name)
    rows = [run_episode(env, demo, seed + i, sc.lead_brake) for i in range(episodes)]
    env.close()
    return {
        "episodes": episodes,
        "collision_rate": float(np.mean([r["crashed"] for r in rows])),
        "mean_speed": float(np.mean([r["speed"] for r in rows])),
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "crashed_seeds": [seed + i for i, r in enumerate(rows) if r["crashed"]],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--kinds", default="rule")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args(argv)
    results = {}
    print("| scenario | demonstrator | episodes | collision rate | success rate | mean speed [m/s] | mean return | s/episode |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for kind in args.kinds.split(","):
        for name in args.scenarios.split(","):
            t0 = time.perf_counter()
            res = evaluate(name, kind, args.episodes, args.seed)
            res["seconds_per_episode"] = (time.perf_counter() - t0) / args.episodes
            results[f"{name}/{kind}"] = res
            print(
                f"| {name} | {kind} | {res['episodes']} | {res['collision_rate']:.0%} | {res['success_rate']:.0%} | {res['mean_speed']:.1f} | "
                f"{res['mean_return']:.2f} | {res['seconds_per_episode']:.1f} |",
                flush=True,
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

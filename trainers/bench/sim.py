"""`expertad-bench sim`: stock vs accelerated highway-env step time per scenario, interleaved in one run.

expertad-bench sim [--scenarios highway,...] [--steps 60] [--actions idle|random] [--json]

Per scenario, two bare highway-env envs (`envs.make.make_raw_env`, fast_sim False and True) are reset with
the same seed and driven with the same actions; their `env.step` calls alternate (stock, fast, stock, fast,
...), so both see the same machine load, and both episodes end together (the fast step gives the same
result). After `--warmup` untimed steps, printed: the median step time of each [ms], the ratio of the medians, and the median of the
per-step ratios (stock / fast of the same transition). Resets are not timed. Read the ratios, not the
absolute times, on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from envs.make import make_raw_env
from envs.scenarios import SCENARIOS
from expertad.contract import Action


def _time_scenario(name: str, steps: int, warmup: int, seed: int, actions: str) -> dict[str, float]:
    stock, fast = make_raw_env(name, fast_sim=False), make_raw_env(name, fast_sim=True)
    rng = np.random.default_rng(seed)
    t_stock: list[float] = []
    t_fast: list[float] = []
    episode = seed
    stock.reset(seed=episode)
    fast.reset(seed=episode)
    while len(t_stock) < warmup + steps:
        action = int(rng.integers(len(Action))) if actions == "random" else int(Action.IDLE)
        t0 = time.perf_counter()
        out_stock = stock.step(action)
        t1 = time.perf_counter()
        out_fast = fast.step(action)
        t2 = time.perf_counter()
        t_stock.append(t1 - t0)
        t_fast.append(t2 - t1)
        if out_stock[2] or out_stock[3] or out_fast[2] or out_fast[3]:
            episode += 1
            stock.reset(seed=episode)
            fast.reset(seed=episode)
    stock.close()
    fast.close()
    a, b = np.asarray(t_stock[warmup:]), np.asarray(t_fast[warmup:])
    return {
        "stock_ms": 1e3 * float(np.median(a)),
        "fast_ms": 1e3 * float(np.median(b)),
        "ratio": float(np.median(a) / np.median(b)),
        "paired_ratio": float(np.median(a / b)),
        "total_ratio": float(a.sum() / b.sum()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="expertad-bench sim", description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenario names")
    parser.add_argument("--steps", type=int, default=60, help="timed steps per scenario (each of stock and fast)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed steps first (caches, allocator)")
    parser.add_argument("--actions", choices=("idle", "random"), default="idle")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args(argv)
    names = [n for n in args.scenarios.split(",") if n]
    for n in names:
        if n not in SCENARIOS:
            parser.error(f"unknown scenario {n!r}; valid: {', '.join(SCENARIOS)}")
    results: dict[str, dict[str, float]] = {}
    if not args.json:
        print(f"highway-env step, stock vs fast_sim (medians over {args.steps} interleaved steps, {args.actions} actions)")
        print(f"{'scenario':<16} {'stock ms':>9} {'fast ms':>8} {'ratio':>7} {'paired':>7} {'total':>7}")
    for name in names:
        r = results[name] = _time_scenario(name, args.steps, args.warmup, args.seed, args.actions)
        if not args.json:
            print(f"{name:<16} {r['stock_ms']:9.2f} {r['fast_ms']:8.2f} {r['ratio']:6.2f}x {r['paired_ratio']:6.2f}x "
                  f"{r['total_ratio']:6.2f}x", flush=True)
    if args.json:
        print(json.dumps({"steps": args.steps, "actions": args.actions, "scenarios": results}))
    else:
        print(f"geometric mean of the ratios: {statistics.geometric_mean(r['ratio'] for r in results.values()):.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""`expertad-bench collect`: demonstrator collection speed with 1 vs 2 workers, side by side.

expertad-bench collect [--scenario highway] [--episodes 6] [--repeats 2] [--cold]

Measures the collection loop of `expertad-collect` (`envs.collect.run_jobs`: demonstrator
episodes through `make_env(..., expert_labels=True)`, episodes handed out one at a time to spawned workers).
By default the workers are started and their envs built before timing (one warm-up episode per
worker and setting), so the figure is the steady-state rate that matters for long collections;
`--cold` times whole `collect()` calls instead (process start, imports and the dataset write
included). The 1- and 2-worker runs alternate (A B A B ...) on the same seeds; the medians and
their ratio are printed (target >= 1.8x on 2 free cores).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

from envs.collect import collect, init_worker, run_jobs


def _warm_rate(scenario: str, episodes: int, seed: int, workers: int, pool) -> float:
    jobs = [(scenario, seed + i, "rule") for i in range(episodes)]
    t0 = time.perf_counter()
    results = run_jobs(jobs, workers, progress=False, pool=pool)
    dt = time.perf_counter() - t0
    return sum(td.batch_size[0] for _, _, td in results) / dt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="expertad-bench collect", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="highway")
    ap.add_argument("--episodes", type=int, default=6, help="episodes per measurement (even: split over 2 workers)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cold", action="store_true", help="time whole collect() calls, worker start-up included")
    args = ap.parse_args(argv)
    rates: dict[int, list[float]] = {1: [], 2: []}
    if args.cold:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(args.repeats):
                for workers in (1, 2):
                    t0 = time.perf_counter()
                    m = collect([args.scenario], args.episodes, args.seed, str(Path(tmp) / f"w{workers}-r{r}"),
                                workers=workers, progress=False)
                    rates[workers].append(m["transitions"] / (time.perf_counter() - t0))
    else:
        torch.set_num_threads(1)
        pool = mp.get_context("spawn").Pool(2, initializer=init_worker)
        try:
            # warm-up: build the env in this process and in both workers (one episode each)
            run_jobs([(args.scenario, args.seed, "rule")], 1, progress=False)
            run_jobs([(args.scenario, args.seed + i, "rule") for i in range(2)], 2, progress=False, pool=pool)
            for _ in range(args.repeats):
                rates[1].append(_warm_rate(args.scenario, args.episodes, args.seed, 1, None))
                rates[2].append(_warm_rate(args.scenario, args.episodes, args.seed, 2, pool))
        finally:
            pool.close()
            pool.join()
    one, two = statistics.median(rates[1]), statistics.median(rates[2])
    mode = "cold (start-up and write included)" if args.cold else "warm workers"
    print(f"scenario {args.scenario}, {args.episodes} episodes x {args.repeats} repeats, interleaved, {mode}; "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(f"1 worker : {one:7.2f} transitions/s  {[round(x, 2) for x in rates[1]]}")
    print(f"2 workers: {two:7.2f} transitions/s  {[round(x, 2) for x in rates[2]]}")
    print(f"ratio 2/1: {two / one:.2f}x (target >= 1.8x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""`expertad-bench env`: observation overhead per scenario, and 1- vs 2-worker collector scaling.

Overhead: per scenario and step (IDLE action, after a warm-up), three nested timings of the same
transition: the bare highway-env `env.step` (its built-in observation is switched to a no-op, so this is the
simulator), our observation builder, and our full TorchRL `env.step` (simulator + structured observation +
facts + transforms). Nesting makes the comparison exact under a changing machine load. Printed: median step
times [ms] and the per-step ratios' medians, (ours - raw) / raw and builder / raw.

Scaling: `MultiSyncCollector` with 1 and with 2 worker processes (random policy; masked actions run as
IDLE), both started up front and their batches alternated, frames/s medians and their ratio.
Machines are shared: read the ratios, not the absolute times.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import numpy as np
import torch
from torchrl.collectors import MultiSyncCollector

from envs.make import env_factory, make_env
from envs.scenarios import SCENARIOS
from expertad.contract import Action
from trainers.rl.learner import shutdown_collector


def _time_overhead(name: str, steps: int, warmup: int, seed: int) -> dict[str, float]:
    """Per step, three nested timings of the same transition: the raw highway-env `env.step` (timed around the
    call our wrapper makes), our observation builder, and our full TorchRL `env.step` around both."""
    ours = make_env(name, seed=seed)
    wrapper = ours.base_env._env
    raw_env, builder = wrapper.env, wrapper.builder
    raw_times: list[float] = []
    build_times: list[float] = []
    raw_step, build = raw_env.step, builder.build

    def timed_raw_step(action):
        t0 = time.perf_counter()
        out = raw_step(action)
        raw_times.append(time.perf_counter() - t0)
        return out

    def timed_build(env):
        t0 = time.perf_counter()
        out = build(env)
        build_times.append(time.perf_counter() - t0)
        return out

    raw_env.step, builder.build = timed_raw_step, timed_build
    td = ours.reset()
    full_times: list[float] = []
    for _ in range(warmup + steps):
        td["action"] = torch.tensor(int(Action.IDLE))
        t0 = time.perf_counter()
        td = ours.step(td)
        full_times.append(time.perf_counter() - t0)
        td = ours.step_mdp(td) if not td["next", "done"].item() else ours.reset()
    ours.close()
    raw = np.asarray(raw_times[warmup:])
    full = np.asarray(full_times[warmup:])
    built = np.asarray(build_times[warmup:])
    return {
        "raw_ms": 1e3 * float(np.median(raw)),
        "ours_ms": 1e3 * float(np.median(full)),
        "build_ms": 1e3 * float(np.median(built)),
        # per-step ratios, then their median: robust to the machine's load changing during the run
        "overhead": float(np.median((full - raw) / raw)),
        "build_ratio": float(np.median(built / raw)),
    }


def _collector_scaling(name: str, frames: int, batches: int, seed: int) -> tuple[list[float], list[float]]:
    """frames/s of a 1-worker and a 2-worker MultiSyncCollector, their batches alternated (A B A B ...).

    Sync workers wait for the main process between batches, so the idle collector does not compete.
    """
    def collector(workers: int) -> MultiSyncCollector:
        factories = [functools.partial(env_factory, name, seed=seed + w) for w in range(workers)]
        return MultiSyncCollector(factories, policy=None, frames_per_batch=frames, total_frames=-1)

    collectors = []
    rates: tuple[list[float], list[float]] = ([], [])
    try:
        collectors = [collector(1), collector(2)]
        iterators = [iter(c) for c in collectors]
        for it in iterators:
            next(it)  # warm-up batch (worker start, first resets)
        for _ in range(batches):
            for rate, it in zip(rates, iterators):
                t0 = time.perf_counter()
                batch = next(it)
                rate.append(batch.numel() / (time.perf_counter() - t0))
    finally:
        for c in collectors:
            shutdown_collector(c)
    return rates


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="expertad-bench env", description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenario names")
    parser.add_argument("--steps", type=int, default=40, help="timed steps per scenario (each of raw and ours)")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--collector-scenario", default="highway")
    parser.add_argument("--frames", type=int, default=60, help="frames per collector batch")
    parser.add_argument("--batches", type=int, default=3, help="timed batches per collector (alternated)")
    parser.add_argument("--skip-collector", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    names = [n for n in args.scenarios.split(",") if n]
    for n in names + [args.collector_scenario]:
        if n not in SCENARIOS:
            parser.error(f"unknown scenario {n!r}; valid: {', '.join(SCENARIOS)}")

    print(f"observation overhead (medians over {args.steps} steps, nested timings, IDLE action, 1 torch thread)")
    print(f"{'scenario':<16} {'raw ms':>8} {'ours ms':>8} {'build ms':>9} {'overhead':>9} {'build/raw':>10}")
    for name in names:
        r = _time_overhead(name, args.steps, args.warmup, args.seed)
        print(f"{name:<16} {r['raw_ms']:8.2f} {r['ours_ms']:8.2f} {r['build_ms']:9.3f} "
              f"{100 * r['overhead']:8.1f}% {100 * r['build_ratio']:9.1f}%", flush=True)

    if not args.skip_collector:
        one, two = _collector_scaling(args.collector_scenario, args.frames, args.batches, args.seed)
        f1, f2 = statistics.median(one), statistics.median(two)
        print(f"\nMultiSyncCollector on {args.collector_scenario!r}, random policy, {args.frames} frames/batch")
        print(f"1 worker: {f1:.1f} frames/s   2 workers: {f2:.1f} frames/s   scaling: {f2 / f1:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

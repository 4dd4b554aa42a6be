"""What a variant's model costs: parameters, GFLOPs per decision, and batch-1 latency.

GFLOPs are counted as `expertad-bench latency` counts them (torch's FlopCounterMode, a multiply-add =
2 FLOPs, one forward of a batch of random observations divided by the batch, so the routing decisions
are averaged), but under `torch.no_grad` instead of `inference_mode`: expertad/attention.py caches
index tensors across calls, and one created in inference mode breaks a later training step in the
same process (inline cells train after this runs). Latency is timed with the variants interleaved call by call (A B C
A B C ..., one thread, batch 1, eval mode, inference mode), so the per-call timings of two variants
are paired by round and a machine-load drift hits every variant alike.
"""

from __future__ import annotations

import copy
import functools
import json
import time
from collections.abc import Mapping
from typing import Any

import torch

from expertad import build_model
from policies import load_policy, model_of
from torch.utils.flop_counter import FlopCounterMode

from trainers.bench.latency import random_obs

__all__ = ["model_cost", "checkpoint_cost", "interleaved_latency"]

GFLOP_BATCH = 16


def count_gflops(model: torch.nn.Module, obs) -> float:
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(obs.clone())
    return counter.get_total_flops() / 1e9


def model_cost(model: torch.nn.Module) -> dict[str, Any]:
    model.eval()
    obs = random_obs(model.cfg, GFLOP_BATCH)
    return {"kind": model.cfg.kind, "params": int(sum(p.numel() for p in model.parameters())),
            "gflops": count_gflops(model, obs) / GFLOP_BATCH, "d_model": model.cfg.d_model,
            "top_k": model.cfg.top_k if model.cfg.kind == "expert" else None}


def config_cost(model_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The cost of a model config before training (random weights; the plan's estimate and width check).

    Counted once per distinct config in a process (a forward pass under FlopCounterMode takes 1-4 s
    on 2 cores, and `prepare()` asks for every variant each time it runs); a copy is returned."""
    return copy.deepcopy(_config_cost(json.dumps(dict(model_cfg), sort_keys=True)))


@functools.lru_cache(maxsize=None)
def _config_cost(model_cfg_json: str) -> dict[str, Any]:
    # the global RNG is left as it was: the random weights come from a generator seeded here
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        return model_cost(build_model(json.loads(model_cfg_json)))


def _load_model(path: str) -> torch.nn.Module:
    actor, _critic, _meta = load_policy(path)
    model = model_of(actor)
    model.eval()
    return model


def checkpoint_cost(path: str) -> dict[str, Any]:
    return model_cost(_load_model(path))


def interleaved_latency(paths: Mapping[str, str], calls: int, warmup: int, seed: int = 0) -> dict[str, list[float]]:
    """Per-call wall-clock milliseconds of every checkpoint's model at batch 1, one thread, interleaved."""
    models = {label: _load_model(path) for label, path in paths.items()}
    if not models:
        return {}
    obs = random_obs(next(iter(models.values())).cfg, 1, seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    out: dict[str, list[float]] = {label: [] for label in models}
    order = list(models)
    try:
        with torch.no_grad():  # not inference_mode: see the module docstring
            for _ in range(warmup):
                for label in order:
                    models[label](obs.clone())
            for i in range(calls):
                for label in order[i % len(order):] + order[: i % len(order)]:
                    td = obs.clone()
                    t0 = time.perf_counter()
                    models[label](td)
                    out[label].append((time.perf_counter() - t0) * 1e3)
    finally:
        torch.set_num_threads(threads)
    return out

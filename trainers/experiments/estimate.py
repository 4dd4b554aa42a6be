"""A run-time estimate printed before a run starts, from a per-cell cost model.

    cell seconds = START_S
                 + BC_S_PER_SAMPLE * transitions * (epochs + dagger rounds * dagger epochs) * model factor
                 + (DAgger roll-out steps + evaluation steps) * (simulator ms of the scenario + POLICY_MS * model factor)
                 + PPO_S_PER_FRAME * PPO frames * model factor
    run seconds  = RUN_OVERHEAD_S + collection + sum(cell seconds) / min(workers, cells) * PARALLEL_SLOWDOWN[workers > 1]

Model factor: the variant's GFLOPs per decision over the default Expert-ADS's (0.0305). Episode
lengths are the scenario's duration (one decision per second) times STEP_FILL. The simulator ms per
step are the fast-step medians of the README's `expertad-bench sim` table plus the observation build.
The constants were measured on this project's 2-core machine (shared with other work, load ~1-2) from
smoke runs' per-stage times (cells.jsonl `times`) and the README's figures; see docs/experiments.md.
"""

from __future__ import annotations

from typing import Any

from envs.scenarios import get_scenario

__all__ = ["estimate", "format_duration"]

START_S = 2.5  # per cell: dataset load, model build, env creation, checkpoint writes (smoke cells: 1.7-2.5 s)
RUN_OVERHEAD_S = 7.0  # per run: plan checks (every variant composed and costed), latency bench, tables, plots
BC_S_PER_SAMPLE = 2.8e-3  # one training sample through forward + backward at d_model 64, batch 64, 1 thread:
# the all-scenario recipe's Expert-ADS BC, 12.5 s per epoch of ~4 500 samples with a second run on the
# other core (runs/all8, this machine; 1.6e-3 in smoke runs underestimated real cells about 2x)
POLICY_MS = 5.0  # one batch-1 policy decision in a roll-out (forward + TensorDict plumbing)
PPO_S_PER_FRAME = 16e-3  # collection + update per frame (README: 63 frames/s with 1 worker)
COLLECT_MS_PER_STEP = 12.0  # rule demonstrator decision + env step + observation, per transition
STEP_FILL = 0.8  # share of the scenario's decision limit an average episode lasts
PARALLEL_SLOWDOWN = 1.25  # cells in 2 processes on 2 cores shared with other work: each runs slower
REFERENCE_GFLOPS = 0.0305  # the default Expert-ADS (d_model 64, top-4 of 8)
SIM_MS = {"highway": 4.3, "highway-dense": 5.9, "merge": 1.8, "roundabout": 5.5, "intersection": 8.9,
          "exit": 5.6, "two-way": 1.7, "emergency-brake": 3.9}  # fast step + observation build [ms]


def steps_of(scenario: str) -> float:
    try:
        duration = float(get_scenario(scenario).full_config().get("duration", 20))
    except Exception:  # noqa: BLE001 - an estimate: fall back to a typical episode
        duration = 20.0
    return duration * STEP_FILL


def _rollout_s(scenarios: list[str], episodes: int, factor: float, max_steps: float | None = None) -> float:
    total = 0.0
    for s in scenarios:
        steps = steps_of(s) if max_steps is None else min(steps_of(s), max_steps)
        total += episodes * steps * (SIM_MS.get(s, 5.0) + POLICY_MS * factor) / 1e3
    return total


def format_duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h} h {m:02d} min" if h else (f"{m} min {s:02d} s" if m else f"{s} s")


def estimate(recipe: dict[str, Any], n_todo_by_variant: dict[str, int], gflops: dict[str, float], workers: int,
             transitions: int | None, collect_needed: bool) -> dict[str, Any]:
    """Seconds: per variant's cell, the collection, and the whole run (only the cells still to run)."""
    collect = recipe["data"]["collect"]
    if transitions is None:
        transitions = int(sum(collect["episodes"] * steps_of(s) for s in collect["scenarios"]))
    collection_s = 0.0
    if collect_needed:
        collection_s = transitions * COLLECT_MS_PER_STEP / 1e3 / max(1, int(collect.get("workers", 1)))
    bc, dagger, ppo = recipe["bc"], recipe["dagger"], recipe["ppo"]
    epochs = int(bc.get("train", {}).get("epochs", 10))
    rounds, d_epochs, d_eps = int(dagger.get("rounds", 0)), int(dagger.get("epochs", 2)), int(dagger.get("episodes", 4))
    d_scen = list(dagger.get("scenarios") or collect["scenarios"])
    d_steps = float(dagger.get("max_steps", 40))
    added = rounds * d_eps * sum(min(steps_of(s), d_steps) for s in d_scen)
    per_cell: dict[str, float] = {}
    for variant, g in gflops.items():
        factor = max(0.3, g / REFERENCE_GFLOPS)
        samples = transitions * epochs + sum((transitions + added * (r + 1) / max(rounds, 1)) * d_epochs
                                             for r in range(rounds))
        t = START_S + BC_S_PER_SAMPLE * samples * factor
        t += rounds * _rollout_s(d_scen, d_eps, factor, d_steps)
        t += PPO_S_PER_FRAME * int(ppo.get("total_frames", 0)) * factor
        for split in recipe["eval"]["splits"].values():
            t += _rollout_s(list(split["scenarios"]), int(split["episodes"]), factor)
        per_cell[variant] = t
    cells_s = sum(per_cell[v] * n for v, n in n_todo_by_variant.items())
    n_cells = sum(n_todo_by_variant.values())
    lanes = max(1, min(workers, n_cells))
    run_s = RUN_OVERHEAD_S + collection_s + cells_s / lanes * (PARALLEL_SLOWDOWN if lanes > 1 else 1.0)
    return {"per_cell_s": per_cell, "collection_s": collection_s, "cells": n_cells, "total_s": run_s,
            "transitions": transitions}

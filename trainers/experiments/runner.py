"""The whole run of `python trainers/experiments.py experiment=NAME size=...`.

plan -> cells (composed and checked) -> estimate (printed) -> the shared dataset (collected once) ->
the cells still to run (inline, or over `workers` spawned processes with one torch thread each; each
finished cell is committed to results/NAME/ by this process) -> latency of the trained models ->
claims, table.md, claims.json, plots.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import torch
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException
from tqdm import tqdm

from envs.collect import collect
from expertad.config import EXPERT_NAMES
from trainers.common.pools import stop_pool
from trainers.config import validate_config
from trainers.config.schema import plain_config
from trainers.experiments import plots
from trainers.experiments.cells import Cell, compose, make_cells, run_cell
from trainers.experiments.costs import config_cost, interleaved_latency
from trainers.experiments.estimate import estimate, format_duration
from trainers.experiments.spec import ConfigError, Plan, experiment_demonstrator, resolve_plan
from trainers.experiments.stats import combine, evaluate_claim, mutual_information
from trainers.experiments.store import ResultStore, atomic_write_text, dumps
from trainers.experiments.tables import markdown_table

__all__ = ["run_experiment", "prepare"]


def _say(msg: str) -> None:
    tqdm.write(f"[experiments] {msg}", file=sys.stderr)


def prepare(cfg: DictConfig) -> tuple[Plan, list[Cell], dict[str, dict[str, Any]]]:
    """The plan, its cells and each variant's model cost; ConfigError for any bad value or override."""
    plan = resolve_plan(cfg)
    try:
        cells = make_cells(plan)
    except (HydraException, OmegaConfBaseException) as err:
        raise ConfigError(f"experiments config: {' '.join(str(err).split())}") from None
    costs, problems = {}, []
    for cell in cells:
        if cell.variant in costs:
            continue
        try:
            bc_cfg = compose("bc", cell.bc_overrides)
            validate_config(bc_cfg, "bc")
            costs[cell.variant] = config_cost(plain_config(bc_cfg.model))
        except (HydraException, OmegaConfBaseException, ConfigError, ValueError) as err:
            problems.append(f"variant {cell.variant}: {' '.join(str(err).split())}")
    if problems:
        raise ConfigError("experiments config: " + "; ".join(problems))
    return plan, cells, costs


def _init_worker() -> None:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    torch.set_num_threads(1)


def _transitions(plan: Plan) -> int | None:
    import json

    total = 0
    for p in plan.data_paths:
        manifest = Path(p) / "manifest.json"
        if not manifest.exists():
            return None
        total += int(json.loads(manifest.read_text())["transitions"])
    return total


def _ensure_dataset(plan: Plan) -> None:
    if plan.recipe["data"]["path"] is not None:
        return
    out = Path(plan.data_paths[0])
    if (out / "manifest.json").exists():
        _say(f"dataset {out} exists: reused")
        return
    c = plan.recipe["data"]["collect"]
    per_group = bool(c.get("per_group", False))
    _say(f"collecting {c['episodes']} episodes {'per skill group' if per_group else 'per scenario'} of "
         f"{len(c['scenarios'])} scenarios (seed {c['seed']}) -> {out}")
    collect(list(c["scenarios"]), int(c["episodes"]), int(c["seed"]), str(out), workers=int(c["workers"]),
            progress=plan.progress, per_group=per_group, demonstrator=experiment_demonstrator(c))


def _run_cells(plan: Plan, todo: list[Cell], store: ResultStore, est: dict[str, Any]) -> None:
    if not todo:
        return
    left_s = {c.key: est["per_cell_s"][c.variant] for c in todo}
    start, ratio, count = time.perf_counter(), 1.0, 0
    bar = tqdm(total=len(todo), desc="cells", unit="cell", file=sys.stderr, mininterval=5.0,
               disable=None if plan.progress else True)
    lanes = max(1, min(plan.workers, len(todo)))

    def done(cell: Cell, record: dict, rows: list) -> None:
        nonlocal ratio, count
        store.add(record, rows)
        spent = time.perf_counter() - start
        left_s.pop(cell.key, None)
        modelled = sum(est["per_cell_s"][c.variant] for c in todo if c.key not in left_s)
        ratio = spent * lanes / modelled if modelled else 1.0
        remaining = sum(left_s.values()) * ratio / lanes
        count += 1
        bar.update(1)
        bar.set_postfix_str(f"left ~{format_duration(remaining)}")
        ds = record["metrics"][next(iter(record["metrics"]))]["overall"]
        _say(f"cell {cell.label} done in {format_duration(record['wall_s'])}: DS {ds['driving_score']:.3f}, "
             f"CR {ds['collision_rate']:.1%} ({count}/{len(todo)}, ~{format_duration(remaining)} left)")

    try:
        if plan.workers <= 1:
            for cell in todo:
                record, rows = run_cell(cell)
                done(cell, record, rows)
        else:
            pool = ProcessPoolExecutor(max_workers=lanes, mp_context=get_context("spawn"), initializer=_init_worker)
            try:
                pending = {pool.submit(run_cell, cell): cell for cell in todo}
                while pending:
                    finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for future in finished:
                        cell = pending.pop(future)
                        record, rows = future.result()
                        done(cell, record, rows)
            except BaseException:  # error, Ctrl-C or SIGTERM: stop now (finished cells are already committed)
                stop_pool(pool)
                raise
            pool.shutdown()
    finally:
        bar.close()


def _latency(plan: Plan, records: list[dict], out_dir: Path) -> dict[str, dict[int, list[float]]]:
    """Interleaved batch-1 timings of every trained model, cached in latency.json by checkpoint hashes."""
    import json

    ident = {f"{r['variant']}|{r['seed']}": r["checkpoint_sha256"] for r in records}
    lat = plan.recipe["latency"]
    path = out_dir / "latency.json"
    if path.exists():
        cached = json.loads(path.read_text())
        if cached.get("checkpoints") == ident and cached.get("calls") == lat["calls"]:
            timings = cached["timings_ms"]
            return _by_variant(timings)
    paths = {f"{r['variant']}|{r['seed']}": r["checkpoint"] for r in records}
    _say(f"latency: {len(paths)} models x {lat['calls']} interleaved batch-1 calls, one thread")
    timings = interleaved_latency(paths, int(lat["calls"]), int(lat["warmup"]))
    atomic_write_text(path, dumps({"checkpoints": ident, "calls": lat["calls"], "warmup": lat["warmup"],
                                   "threads": 1, "batch": 1, "timings_ms": timings}) + "\n")
    return _by_variant(timings)


def _by_variant(timings: dict[str, list[float]]) -> dict[str, dict[int, list[float]]]:
    out: dict[str, dict[int, list[float]]] = {}
    for label, values in timings.items():
        variant, seed = label.rsplit("|", 1)
        out.setdefault(variant, {})[int(seed)] = list(values)
    return out


def finalize(plan: Plan, store: ResultStore, cells: list[Cell]) -> dict[str, Any]:
    """Latency, claims, table.md, claims.json and the plots from the finished cells of this config."""
    import statistics

    records = store.current({c.key for c in cells})
    rows = store.rebuild_episodes(records)
    by_variant: dict[str, list[dict]] = {}
    for r in rows:
        by_variant.setdefault(r["variant"], []).append(r)
    latency = _latency(plan, records, plan.out_dir)
    costs: dict[str, dict[str, Any]] = {}
    for r in records:
        c = costs.setdefault(r["variant"], dict(r["model"]))
        c.setdefault("_lat", []).extend(latency.get(r["variant"], {}).get(int(r["seed"]), []))
    for c in costs.values():
        lat = c.pop("_lat")
        c["latency_ms"] = statistics.median(lat) if lat else None
    claims = [evaluate_claim(c, by_variant, plan.alpha, latency) for c in plan.claims]
    by_id = {c["id"]: c for c in claims}
    compound = [combine(c, by_id) for c in plan.compound]
    usage, mi = {}, {}
    routed = [v for v in plan.variants if any(r.get("expert_counts") for r in by_variant.get(v, []))]
    pngs = [plots.metrics_plot(list(plan.variants), by_variant, list(plan.splits), plan.out_dir / "metrics.png")]
    if routed and (plan.kind == "specialisation" or plan.kind == "table1"):
        focus = [r for r in by_variant[routed[0]] if r["split"] == next(iter(plan.splits))]
        n = len(focus[0]["expert_counts"])
        names = list(EXPERT_NAMES) if n == len(EXPERT_NAMES) else [f"expert_{i}" for i in range(n)]
        usage = plots.usage_by(focus, "skill", names)
        mi = {label: mutual_information(focus, label, plan.permutations) for label in ("scenario", "skill")}
        png = plots.usage_heatmap(usage, f"expert choice x skill group: {routed[0]}", plan.out_dir / "specialisation.png")
        if png:
            pngs.append(png)
    summary = {"experiment": plan.name, "size": plan.size, "alpha": plan.alpha, "claims": claims,
               "compound": compound, "mutual_information": mi, "costs": costs,
               "cells": [{"variant": r["variant"], "seed": r["seed"], "checkpoint_sha256": r["checkpoint_sha256"]}
                         for r in records]}
    atomic_write_text(plan.out_dir / "claims.json", dumps(summary) + "\n")
    atomic_write_text(plan.out_dir / "table.md", markdown_table(plan, by_variant, costs, claims, compound, usage, mi))
    _say(f"wrote {plan.out_dir / 'table.md'}, claims.json, " + ", ".join(p.name for p in pngs))
    for c in claims + compound:
        _say(f"claim {c['id']}: {c['verdict']}")
    return summary


def run_experiment(cfg: DictConfig) -> dict[str, Any]:
    t0 = time.perf_counter()
    plan, cells, costs = prepare(cfg)
    store = ResultStore(plan.out_dir)
    finished = store.finished()
    todo = [c for c in cells if c.key not in finished]
    n_todo: dict[str, int] = {}
    for c in todo:
        n_todo[c.variant] = n_todo.get(c.variant, 0) + 1
    needs_data = plan.recipe["data"]["path"] is None and _transitions(plan) is None
    est = estimate(plan.recipe, n_todo, {v: c["gflops"] for v, c in costs.items()}, plan.workers,
                   _transitions(plan), needs_data)
    _say(f"{plan.name} ({plan.size}): {len(plan.variants)} variants x {len(plan.seeds)} seeds = {len(cells)} cells, "
         f"{len(cells) - len(todo)} already done; results -> {plan.out_dir}")
    for v, c in costs.items():
        _say(f"  {v}: {c['params']:,} params, {c['gflops']:.4f} GFLOPs/decision, ~{format_duration(est['per_cell_s'][v])}"
             f" per cell")
    _say(f"estimated run time: {format_duration(est['total_s'])} ({est['cells']} cells on {plan.workers} worker(s)"
         + (f", collection ~{format_duration(est['collection_s'])}" if needs_data else "")
         + "; cost model and its measured constants: trainers/experiments/estimate.py)")
    if plan.dry_run:
        return {"plan": plan.name, "estimate": est}
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(plan.out_dir / "plan.json", dumps({"experiment": plan.name, "size": plan.size,
                                                          "variants": plan.variants, "seeds": plan.seeds,
                                                          "recipe": plan.recipe, "estimate": est}) + "\n")
    _ensure_dataset(plan)
    _run_cells(plan, todo, store, est)
    summary = finalize(plan, store, cells)
    _say(f"done in {format_duration(time.perf_counter() - t0)} (estimated {format_duration(est['total_s'])})")
    return summary

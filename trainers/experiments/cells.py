"""One cell: a variant x a training seed, run as the recipe says, then evaluated.

    cells = make_cells(plan)            # every variant x seed, with its composed overrides
    record, episodes = run_cell(cell)   # BC (+ DAgger) -> [PPO] -> closed-loop evaluation

A cell's BC stage is exactly `python trainers/bc.py <cell.bc_overrides>` (the same Hydra
composition of configs/bc.yaml) and its PPO stage `python trainers/ppo_finetune.py <cell.ppo_overrides>`.
Work folders are `work_dir/<variant>-s<seed>-<config hash>`, so a changed recipe never reuses an old run.
The hash covers the variant's resolved model (every ModelConfig field, defaults included), so a changed
default model does not reuse one either.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hydra import compose as hydra_compose
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

from envs.scenarios import get_scenario
from policies.models import model_config
from trainers.bc import train as train_bc
from trainers.common.cli import compose_config
from trainers.config.schema import plain_config
from trainers.evaluation.metrics import (
    EpisodeRecord,
    driving_score,
    episode_mean_speed,
    episode_return,
    is_success,
    route_completion,
)
from trainers.evaluation.runner import PolicySpec, evaluate_policies
from trainers.evaluation.stats import percentile
from trainers.experiments.costs import checkpoint_cost
from trainers.experiments.spec import Plan, experiment_demonstrator, short_hash
from trainers.rl.loop import train_ppo

__all__ = ["Cell", "make_cells", "compose", "run_cell", "sha256_of", "hydra_value", "flatten"]


@dataclass
class Cell:
    variant: str
    seed: int
    config_hash: str
    work_dir: str
    bc_overrides: list[str]
    ppo_overrides: list[str] = field(default_factory=list)  # empty: no PPO stage
    ppo_checkpoint: str = "last"
    splits: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def key(self) -> tuple[str, int, str]:
        return (self.variant, self.seed, self.config_hash)

    @property
    def label(self) -> str:
        return f"{self.variant} seed {self.seed}"


def hydra_value(value: Any) -> str:
    """A value as a Hydra override literal."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(hydra_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{hydra_value(v)}" for k, v in value.items()) + "}"
    text = str(value)
    return text if all(c.isalnum() or c in "/._-" for c in text) and text else json.dumps(text)


def flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> dotted keys (dict leaves under an `overrides` key stay whole: env overrides)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value and not dotted.endswith("overrides"):
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def compose(config_name: str, overrides: list[str]) -> DictConfig:
    """configs/<config_name>.yaml with `overrides`, inside a running Hydra app or outside one."""
    if GlobalHydra.instance().is_initialized():  # inline cells run inside trainers/experiments.py's app
        return hydra_compose(config_name=config_name, overrides=list(overrides))
    return compose_config(config_name, overrides)


def _ppo_variant_overrides(variant_overrides: list[str], base_ppo: DictConfig) -> list[str]:
    """The variant's overrides that PPO has too (loss.switch_coeff, ...); model.* comes from the BC checkpoint."""
    keep = []
    for item in variant_overrides:
        key = item.split("=", 1)[0].lstrip("+~")
        if key == "model" or key.startswith("model."):
            continue
        if OmegaConf.select(base_ppo, key, default="__missing__") != "__missing__":
            keep.append(item)
    return keep


def resolved_model(overrides: list[str]) -> dict[str, Any]:
    """Every ModelConfig field of the model that BC builds under `overrides` (configs/model/*.yaml and
    ModelConfig's own defaults included; observation sizes as configured, before the data sets them)."""
    model_overrides = [o for o in overrides if o.split("=", 1)[0].lstrip("+~").split(".")[0] == "model"]
    return model_config(compose("bc", model_overrides).model).to_dict()


def make_cells(plan: Plan) -> list[Cell]:
    """Every selected variant x training seed (variant-major order), composed and checked by Hydra."""
    recipe = plan.recipe
    data_paths = plan.data_paths
    data_value = data_paths[0] if len(data_paths) == 1 else data_paths
    shared = [f"{k}={hydra_value(v)}" for k, v in flatten(recipe["bc"]).items()]
    shared += [f"dagger.{k}={hydra_value(v)}" for k, v in recipe["dagger"].items()]
    if "demonstrator" not in recipe["dagger"]:  # DAgger labels with the data's driver unless the recipe says
        shared.append(f"dagger.demonstrator={experiment_demonstrator(recipe['data']['collect'])}")
    ppo_frames = int(recipe["ppo"]["total_frames"])
    base_ppo = compose("ppo_finetune", ["init=placeholder.pt"]) if ppo_frames > 0 else None
    cells = []
    for variant, overrides in plan.variants.items():
        model = resolved_model(overrides)
        for seed in plan.seeds:
            ident = {"variant": variant, "seed": seed, "overrides": overrides, "model": model, "data": recipe["data"],
                     "bc": recipe["bc"], "dagger": recipe["dagger"], "ppo": recipe["ppo"],
                     "eval": recipe["eval"]}
            digest = short_hash(ident)
            work = plan.work_dir / f"{variant.replace('/', '_')}-s{seed}-{digest}"
            bc = [f"seed={seed}", f"run_dir={work / 'bc'}", f"data.path={hydra_value(data_value)}",
                  *shared, *overrides]
            ppo: list[str] = []
            if ppo_frames > 0:
                ppo = [f"init={work / 'bc' / 'checkpoints' / 'best.pt'}", f"run_dir={work / 'ppo'}", f"seed={seed}",
                       f"train.total_frames={ppo_frames}",
                       f"env.scenarios={hydra_value(list(recipe['ppo']['scenarios']))}",
                       *[f"{k}={hydra_value(v)}" for k, v in flatten(recipe["ppo"].get("overrides") or {}).items()],
                       *_ppo_variant_overrides(overrides, base_ppo)]
            cells.append(Cell(variant, seed, digest, str(work), bc, ppo, str(recipe["ppo"].get("checkpoint", "last")),
                              plan.splits))
    return cells


def sha256_of(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def episode_row(cell: Cell, split: str, ep: EpisodeRecord) -> dict[str, Any]:
    """One line of episodes.jsonl: what a paired test needs, keyed by (variant, seed, split, scenario, eval_seed)."""
    return {"variant": cell.variant, "seed": cell.seed, "config_hash": cell.config_hash, "split": split,
            "scenario": ep.scenario, "skill": get_scenario(ep.scenario).skill, "eval_seed": ep.seed,
            "collision": bool(ep.crashed), "success": bool(is_success(ep)), "driving_score": driving_score(ep),
            "route_completion": route_completion(ep), "return": episode_return(ep),
            "mean_speed": episode_mean_speed(ep), "steps": ep.steps,
            "latency_ms": percentile(ep.latencies_ms, 50), "expert_counts": list(ep.expert_counts)}


def _strip(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if not k.endswith("_ci")}


def run_cell(cell: Cell) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Train and evaluate one cell; returns (its cells.jsonl record, its episodes.jsonl rows)."""
    start = time.perf_counter()
    times: dict[str, float] = {}
    work = Path(cell.work_dir)
    bc_overrides = list(cell.bc_overrides)
    if (work / "bc" / "checkpoints" / "last.pt").exists():
        bc_overrides.append("resume=true")  # an interrupted cell continues its BC run
    bc_cfg = compose("bc", bc_overrides)
    t0 = time.perf_counter()
    bc_result = train_bc(bc_cfg)
    if bc_result.get("interrupted"):
        raise KeyboardInterrupt
    times["bc_s"] = time.perf_counter() - t0
    checkpoint = work / "bc" / "checkpoints" / "best.pt"
    config: dict[str, Any] = {"bc": plain_config(bc_cfg), "bc_overrides": cell.bc_overrides}
    ppo_summary = None
    if cell.ppo_overrides:
        ppo_cfg = compose("ppo_finetune", cell.ppo_overrides)
        t0 = time.perf_counter()
        ppo_summary = train_ppo(ppo_cfg)
        if ppo_summary.get("interrupted"):
            raise KeyboardInterrupt
        times["ppo_s"] = time.perf_counter() - t0
        config["ppo"], config["ppo_overrides"] = plain_config(ppo_cfg), cell.ppo_overrides
        checkpoint = work / "ppo" / "checkpoints" / f"{cell.ppo_checkpoint}.pt"
    t0 = time.perf_counter()
    metrics: dict[str, Any] = {}
    rows: list[dict[str, Any]] = []
    spec = PolicySpec(cell.variant, "checkpoint", str(checkpoint))
    for split, s in cell.splits.items():
        res = evaluate_policies([spec], list(s["scenarios"]), int(s["episodes"]), int(s["seed"]),
                                dict(s.get("overrides") or {}), deterministic=True, workers=1, progress=False)
        pol = res["policies"][cell.variant]
        metrics[split] = {"overall": _strip(pol["overall"]),
                          "groups": {g: _strip(v) for g, v in pol["groups"].items()},
                          "scenarios": {n: _strip(v) for n, v in pol["scenarios"].items()}}
        rows += [episode_row(cell, split, EpisodeRecord.from_dict(r)) for r in pol["episode_records"]]
    times["eval_s"] = time.perf_counter() - t0
    record = {"variant": cell.variant, "seed": cell.seed, "config_hash": cell.config_hash,
              "checkpoint": str(checkpoint), "checkpoint_sha256": sha256_of(checkpoint),
              "model": checkpoint_cost(str(checkpoint)), "metrics": metrics,
              "bc_validation": {k: v for k, v in bc_result.items() if isinstance(v, (int, float, bool))},
              "ppo": None if ppo_summary is None else {"counters": ppo_summary.get("counters")},
              "config": config, "times": times, "wall_s": time.perf_counter() - start,
              "transitions": _transitions(bc_cfg)}
    return record, rows


def _transitions(bc_cfg: DictConfig) -> int | None:
    path = bc_cfg.data.path
    paths = [path] if isinstance(path, str) else list(path or [])
    total = 0
    for p in paths:
        try:
            total += int(json.loads((Path(str(p)) / "manifest.json").read_text())["transitions"])
        except (OSError, KeyError, ValueError):
            return None
    return total


def cell_to_dict(cell: Cell) -> dict[str, Any]:
    return asdict(cell)

"""The top-level keys of configs/experiments.yaml as a Hydra structured config (`experiments_schema`).

The nested parts (`experiment`, `recipe`, `sizes`) are free-form here and checked by `spec.resolve_plan`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

__all__ = ["ExperimentsConfig", "register_experiments_schema"]


@dataclass
class ExperimentsConfig:
    experiment: Any = MISSING  # configs/experiment/<name>.yaml: name, title, kind, variants, claims
    recipe: Any = MISSING  # configs/experiment/recipe/*.yaml: data, bc, dagger, ppo, eval, latency
    sizes: Any = MISSING  # smoke | reduced | full: seeds, variants, recipe overrides
    size: str = "full"
    workers: int = 2
    out_dir: str = "results/${experiment.name}"
    work_dir: str = "runs/experiments/${experiment.name}"  # run folders (checkpoints) of the cells
    dry_run: bool = False
    progress_bar: bool = True
    alpha: float = 0.05


def register_experiments_schema() -> None:
    ConfigStore.instance().store(name="experiments_schema", node=ExperimentsConfig)

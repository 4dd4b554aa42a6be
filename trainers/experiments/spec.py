"""The resolved plan of one run: experiment x size, merged onto the recipe, checked in one go.

    plan = resolve_plan(cfg)          # cfg: the composed configs/experiments.yaml; ConfigError on problems

Merge order: recipe (configs/experiment/recipe/) <- the experiment's own `recipe` <- sizes[size].recipe
(Hydra already merged an experiment's `sizes` overrides into `sizes`). Every problem is listed in one
`ConfigError` (one line, exit 2 from the entry point), before any dataset or env is touched.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from envs.make import scenario_config
from envs.scenarios import SCENARIOS, get_scenario
from expertad.errors import InputError
from trainers.config.validate import ConfigError

__all__ = ["METRICS", "KINDS", "Plan", "resolve_plan", "dataset_dir", "short_hash", "ConfigError"]

# Per-episode outcomes a claim can test (trainers/experiments/stats.py); latency is tested on the
# interleaved per-call timings of costs.py.
METRICS = ("collision", "success", "driving_score", "route_completion", "return", "latency")
KINDS = ("table1", "sweep", "specialisation")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")  # used in folder names and Hydra overrides


def short_hash(obj: Any, n: int = 10) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:n]


def experiment_demonstrator(collect: dict[str, Any]) -> str:
    """Who drives and labels an experiment's data: `data.collect.demonstrator`, by default the rule driver
    (the driver of every committed result; `teacher` makes the search teach where envs.demonstrator says)."""
    return str(collect.get("demonstrator", "rule"))


def dataset_dir(collect: dict[str, Any]) -> Path:
    """Where a collected dataset lives: one folder per (scenarios, episodes, seed), shared by experiments."""
    key = {k: collect[k] for k in ("scenarios", "episodes", "seed")}
    if experiment_demonstrator(collect) != "rule":  # (the rule driver's folders keep their names)
        key["demonstrator"] = experiment_demonstrator(collect)
    if collect.get("per_group"):  # (the key of a per-scenario spec is as before: its folder is reused)
        key["per_group"] = True
    tag = "g" if collect.get("per_group") else "e"
    return Path(str(collect["out"])) / f"{tag}{collect['episodes']}-s{collect['seed']}-{short_hash(key, 8)}"


@dataclass
class Plan:
    name: str
    title: str
    kind: str
    size: str
    variants: dict[str, list[str]]  # selected variants (in order) -> Hydra overrides of configs/bc.yaml
    seeds: list[int]
    recipe: dict[str, Any]
    claims: list[dict[str, Any]]
    compound: list[dict[str, Any]]
    out_dir: Path
    work_dir: Path
    workers: int
    alpha: float
    progress: bool
    dry_run: bool
    permutations: int = 2000
    all_variants: list[str] = field(default_factory=list)

    @property
    def data_paths(self) -> list[str]:
        path = self.recipe["data"]["path"]
        if path is None:
            return [str(dataset_dir(self.recipe["data"]["collect"]))]
        return [str(path)] if isinstance(path, str) else [str(p) for p in path]

    @property
    def train_scenarios(self) -> list[str]:
        return list(self.recipe["data"]["collect"]["scenarios"])

    @property
    def splits(self) -> dict[str, dict[str, Any]]:
        return self.recipe["eval"]["splits"]


def _container(node: Any) -> Any:
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _scenarios(where: str, value: Any, problems: list[str]) -> None:
    if not isinstance(value, list) or not value:
        problems.append(f"{where}={value!r}: expected a non-empty list of scenarios")
        return
    bad = [s for s in value if s not in SCENARIOS]
    if bad:
        problems.append(f"{where}: unknown scenario(s) {', '.join(map(str, bad))} (known: {', '.join(SCENARIOS)})")


def _check_recipe(recipe: dict[str, Any], problems: list[str]) -> None:
    for key in ("data", "bc", "dagger", "ppo", "eval", "latency"):
        if not isinstance(recipe.get(key), dict):
            problems.append(f"recipe.{key}: expected a mapping")
    if problems:
        return
    data = recipe["data"]
    collect = data.get("collect") or {}
    if data.get("path") is None or collect:
        _scenarios("recipe.data.collect.scenarios", collect.get("scenarios"), problems)
    if data.get("path") is None:
        for key, low in (("episodes", 2), ("workers", 1)):
            if not (_is_int(collect.get(key)) and collect[key] >= low):
                problems.append(f"recipe.data.collect.{key}={collect.get(key)!r}: expected an integer >= {low}")
        if not _is_int(collect.get("seed")):
            problems.append(f"recipe.data.collect.seed={collect.get('seed')!r}: expected an integer")
    dagger = recipe["dagger"]
    for key in ("rounds", "episodes", "epochs"):
        if key in dagger and not (_is_int(dagger[key]) and dagger[key] >= 0):
            problems.append(f"recipe.dagger.{key}={dagger[key]!r}: expected an integer >= 0")
    if dagger.get("scenarios") is not None:
        _scenarios("recipe.dagger.scenarios", dagger["scenarios"], problems)
    ppo = recipe["ppo"]
    if not (_is_int(ppo.get("total_frames")) and ppo["total_frames"] >= 0):
        problems.append(f"recipe.ppo.total_frames={ppo.get('total_frames')!r}: expected an integer >= 0 (0 = no PPO)")
    if ppo.get("scenarios") is not None:
        _scenarios("recipe.ppo.scenarios", ppo["scenarios"], problems)
    if ppo.get("checkpoint", "last") not in ("last", "best"):
        problems.append(f"recipe.ppo.checkpoint={ppo.get('checkpoint')!r}: expected 'last' or 'best'")
    splits = recipe["eval"].get("splits")
    if not isinstance(splits, dict) or not splits:
        problems.append("recipe.eval.splits: expected a non-empty mapping of split name -> {scenarios, episodes, seed}")
        return
    for name, split in splits.items():
        where = f"recipe.eval.splits.{name}"
        if not isinstance(split, dict):
            problems.append(f"{where}: expected a mapping")
            continue
        _scenarios(f"{where}.scenarios", split.get("scenarios"), problems)
        if not (_is_int(split.get("episodes")) and split["episodes"] >= 1):
            problems.append(f"{where}.episodes={split.get('episodes')!r}: expected an integer >= 1")
        if not _is_int(split.get("seed")):
            problems.append(f"{where}.seed={split.get('seed')!r}: expected an integer")
        if not isinstance(split.get("overrides", {}), dict):
            problems.append(f"{where}.overrides: expected a mapping of highway-env config keys")
        elif split.get("overrides") and isinstance(split.get("scenarios"), list):
            for name in (s for s in split["scenarios"] if s in SCENARIOS):
                try:  # the evaluation's own check of overrides, before any cell trains
                    scenario_config(get_scenario(name), dict(split["overrides"]))
                except InputError as err:
                    problems.append(f"{where}.overrides: {' '.join(str(err).split())}")
    lat = recipe["latency"]
    for key, low in (("calls", 2), ("warmup", 0)):
        if not (_is_int(lat.get(key)) and lat[key] >= low):
            problems.append(f"recipe.latency.{key}={lat.get(key)!r}: expected an integer >= {low}")


def _check_claims(claims: Any, compound: Any, variants: dict, splits: dict, problems: list[str]) -> None:
    if not isinstance(claims, list):
        problems.append("experiment.claims: expected a list")
        return
    ids = set()
    for i, claim in enumerate(claims):
        where = f"experiment.claims[{i}]"
        if not isinstance(claim, dict) or not claim.get("id"):
            problems.append(f"{where}: expected a mapping with id, text, a, b, metric, better")
            continue
        ids.add(claim["id"])
        for side in ("a", "b"):
            if claim.get(side) not in variants:
                problems.append(f"{where}.{side}={claim.get(side)!r}: not a variant of this experiment")
        if claim.get("metric") not in METRICS:
            problems.append(f"{where}.metric={claim.get('metric')!r}: expected one of {', '.join(METRICS)}")
        if claim.get("better") not in ("lower", "higher"):
            problems.append(f"{where}.better={claim.get('better')!r}: expected 'lower' or 'higher'")
        if claim.get("split") is not None and claim["split"] not in splits:
            problems.append(f"{where}.split={claim['split']!r}: not an evaluation split ({', '.join(splits)})")
    for i, comp in enumerate(compound or []):
        missing = [c for c in comp.get("all_of", []) if c not in ids]
        if missing or not comp.get("id"):
            problems.append(f"experiment.compound[{i}]: unknown claim id(s) {missing}")


def resolve_plan(cfg: DictConfig) -> Plan:
    """The plan of `cfg`; raises ConfigError naming every problem."""
    problems: list[str] = []
    exp = _container(cfg.experiment) or {}
    sizes = _container(cfg.sizes) or {}
    size = str(cfg.size)
    if size not in sizes:
        raise ConfigError(f"experiments config: size={size!r}: expected one of {', '.join(sizes)}")
    chosen = sizes[size] or {}
    recipe = OmegaConf.to_container(OmegaConf.merge(OmegaConf.create(_container(cfg.recipe)),
                                                    OmegaConf.create(chosen.get("recipe") or {})), resolve=True)
    name = exp.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        problems.append(f"experiment.name={name!r}: expected a name of letters, digits, '-', '_'")
    kind = exp.get("kind", "sweep")
    if kind not in KINDS:
        problems.append(f"experiment.kind={kind!r}: expected one of {', '.join(KINDS)}")
    variants = exp.get("variants")
    if not isinstance(variants, dict) or not variants:
        problems.append("experiment.variants: expected a mapping of variant name -> list of configs/bc.yaml overrides")
        variants = {}
    for vname, overrides in variants.items():
        if not _NAME.match(str(vname)):
            problems.append(f"experiment.variants: bad variant name {vname!r}")
        if not isinstance(overrides, list) or not all(isinstance(o, str) and "=" in o for o in overrides):
            problems.append(f"experiment.variants.{vname}: expected a list of 'key=value' overrides")
    selected = chosen.get("variants")
    if selected is None:
        selected = list(variants)
    elif not isinstance(selected, list) or [v for v in selected if v not in variants]:
        problems.append(f"sizes.{size}.variants={selected!r}: expected a list of variants of {name} "
                        f"({', '.join(variants)})")
        selected = []
    seeds = chosen.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(_is_int(s) and s >= 0 for s in seeds) \
            or len(set(seeds)) != len(seeds):
        problems.append(f"sizes.{size}.seeds={seeds!r}: expected a non-empty list of distinct integers >= 0")
        seeds = []
    if not (_is_int(cfg.workers) and cfg.workers >= 1):
        problems.append(f"workers={cfg.workers!r}: expected an integer >= 1")
    if not 0 < float(cfg.alpha) < 1:
        problems.append(f"alpha={cfg.alpha!r}: expected a number in (0, 1)")
    _check_recipe(recipe, problems)
    splits = recipe.get("eval", {}).get("splits") or {}
    _check_claims(exp.get("claims", []), exp.get("compound", []), variants, splits, problems)
    perms = exp.get("permutations", 2000)
    if not (_is_int(perms) and perms >= 0):
        problems.append(f"experiment.permutations={perms!r}: expected an integer >= 0")
    if problems:
        raise ConfigError("experiments config: " + "; ".join(problems))
    if recipe["dagger"].get("scenarios") is None:
        recipe["dagger"]["scenarios"] = list(recipe["data"]["collect"]["scenarios"])
    if recipe["ppo"].get("scenarios") is None:
        recipe["ppo"]["scenarios"] = list(recipe["data"]["collect"]["scenarios"])
    for split in splits.values():
        split.setdefault("overrides", {})
    return Plan(name=name, title=str(exp.get("title", name)), kind=kind, size=size,
                variants={v: list(variants[v]) for v in selected}, seeds=list(seeds), recipe=recipe,
                claims=list(exp.get("claims") or []), compound=list(exp.get("compound") or []),
                out_dir=Path(str(cfg.out_dir)), work_dir=Path(str(cfg.work_dir)), workers=int(cfg.workers),
                alpha=float(cfg.alpha), progress=bool(cfg.progress_bar), dry_run=bool(cfg.dry_run),
                permutations=int(perms), all_variants=list(variants))

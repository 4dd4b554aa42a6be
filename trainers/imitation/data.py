"""The BC training set: logged datasets (and DAgger parts) as one indexable set, split by episode."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase

from envs.collect import collect, stale_scenarios
from envs.dataset import DatasetError, load_dataset, read_manifest
from expertad.contract import OBS_KEYS, key_name
from trainers.objectives.bc import BC_KEYS, TARGET_KEYS, bc_view

__all__ = ["BCData", "ensure_default_dataset", "data_obs_shapes", "make_bc_data", "epoch_batches"]


class BCData:
    """Training data as a list of parts (the logged set, then one per DAgger round); indexable as one."""

    def __init__(self, parts: Sequence[TensorDictBase] = ()):
        self.parts: list[TensorDictBase] = []
        for p in parts:
            self.add(p)

    def add(self, part: TensorDictBase) -> None:
        missing = [k for k in BC_KEYS if k not in part.keys(True)]
        if missing:
            raise ValueError(f"training part lacks {missing}")
        self.parts.append(part.select(*BC_KEYS))

    def __len__(self) -> int:
        return sum(p.batch_size[0] for p in self.parts)

    def actions(self) -> torch.Tensor:
        """Every part's logged actions, in index order [N]."""
        return torch.cat([p["action"].reshape(-1) for p in self.parts]) if self.parts else torch.zeros(0, dtype=torch.long)

    def __getitem__(self, index: torch.Tensor) -> TensorDict:
        if len(self.parts) == 1:
            return self.parts[0][index]
        offsets = torch.tensor([0] + [p.batch_size[0] for p in self.parts]).cumsum(0)
        pieces, order = [], []
        for i, part in enumerate(self.parts):
            sel = (index >= offsets[i]) & (index < offsets[i + 1])
            if sel.any():
                pieces.append(part[index[sel] - offsets[i]])
                order.append(sel.nonzero().squeeze(-1))
        batch = torch.cat(pieces)
        inverse = torch.empty_like(index)
        inverse[torch.cat(order)] = torch.arange(index.numel())
        return batch[inverse]


def ensure_default_dataset(cfg) -> Path:
    """The dataset of `data.default` (the embedded demo: highway + merge, a few episodes; a recipe
    may set another), collected on first use and reused while its manifest exists and its scenarios
    and teacher are defined as now (otherwise collected again: it is this config's cache)."""
    out = Path(cfg.data.default.out)
    stale: list[str] = []
    if (out / "manifest.json").is_file():
        stale = stale_scenarios(read_manifest(out))
        if not stale:
            return out
    d = cfg.data.default
    per_group = bool(d.get("per_group", False))
    why = (f"{out} holds episodes of {', '.join(stale)} as defined before (scenario or teacher): collecting it "
           f"again" if stale else f"no data.path given: collecting the default dataset into {out}")
    print(f"[bc] {why} ({', '.join(d.scenarios)}, {d.episodes} episodes {'per skill group' if per_group else 'each'})")
    collect(list(d.scenarios), episodes=int(d.episodes), seed=int(d.seed), out=str(out), workers=int(d.workers),
            per_group=per_group, demonstrator=str(d.get("demonstrator", "teacher")), force=bool(stale))
    return out


def _data_paths(cfg) -> list[Path]:
    path = cfg.data.path
    if path is None:
        return [ensure_default_dataset(cfg)]
    if isinstance(path, str):
        return [Path(path)]
    return [Path(str(p)) for p in path]


def data_obs_shapes(cfg) -> dict[str, tuple[int, ...]]:
    """The per-sample observation shapes (policies.OBS_KEYS, dotted names) the manifests of `data.path`
    record: what the model reads where its config does not set the sizes. DatasetError where two
    datasets listed disagree."""
    names = [key_name(k) for k in OBS_KEYS]
    shapes: dict[str, tuple[int, ...]] = {}
    first = None
    for path in _data_paths(cfg):
        fields = read_manifest(path).get("fields") or {}
        missing = [n for n in names if n not in fields]
        if missing:
            raise DatasetError(f"{str(path)!r}: field {missing[0]!r} (an observation the model reads) is missing "
                               f"from the dataset")
        here = {n: tuple(fields[n]["shape"]) for n in names}
        if first is None:
            first, shapes = path, here
        elif here != shapes:
            diff = sorted(n for n in set(here) | set(shapes) if here.get(n) != shapes.get(n))
            raise DatasetError(f"datasets {str(first)!r} and {str(path)!r} hold different observations: "
                               + "; ".join(f"{n} {list(shapes.get(n) or [])} / {list(here.get(n) or [])}" for n in diff))
    return shapes


def make_bc_data(cfg, obs_shapes: Mapping) -> tuple[BCData, TensorDict, dict[str, Any]]:
    """(train BCData, validation view, manifest) for cfg.data; DatasetError before heavy work.

    `data.path` is one dataset folder or a list of them (each split by episode on its own, then joined).
    """
    paths = _data_paths(cfg)
    manifests = [read_manifest(p) for p in paths]  # fast checks (folder, manifest, schema) before hashing
    drop_stale = bool(cfg.data.get("drop_stale_scenarios", False))
    stale = {str(p): stale_scenarios(m) for p, m in zip(paths, manifests)}
    if any(stale.values()) and not drop_stale:
        listed = "; ".join(f"{p}: {', '.join(names)}" for p, names in stale.items() if names)
        raise DatasetError(f"dataset episodes of scenarios (or their teacher) defined otherwise now ({listed}): re-collect them "
                           f"(expertad-collect), or set data.drop_stale_scenarios=true to train without them")
    gamma = float(cfg.loss.gamma)
    train, vals = BCData(), []
    for path in paths:
        loaded = load_dataset(path, expected_shapes=dict(obs_shapes), verify_checksums=bool(cfg.data.verify_checksums),
                              val_fraction=float(cfg.data.val_fraction), seed=int(cfg.seed))
        for key in TARGET_KEYS:
            if key != "return_to_go" and key not in loaded.train.keys(True):
                raise DatasetError(f"{path}: field {key!r} (BC target) is missing from the dataset")
        if stale[str(path)]:
            loaded = _without_scenarios(loaded, stale[str(path)])
            print(f"[bc] {path}: left out the episodes of {', '.join(stale[str(path)])} (scenario or teacher defined otherwise now; "
                  f"data.drop_stale_scenarios=true): {loaded.train.batch_size[0] + loaded.val.batch_size[0]} "
                  f"transitions kept")
            if loaded.train.batch_size[0] == 0:
                raise DatasetError(f"{path}: no training episodes left once the stale scenarios are dropped")
        if loaded.val.batch_size[0] == 0:
            raise DatasetError(f"{path}: no validation episodes (the dataset holds {loaded.manifest['episodes']} "
                               f"episode(s))")
        train.add(bc_view(loaded.train, gamma))  # returns-to-go per dataset, before joining
        vals.append(bc_view(loaded.val, gamma))
        del loaded
    manifest = manifests[0] if len(manifests) == 1 else {
        "episodes": sum(m["episodes"] for m in manifests),
        "transitions": sum(m["transitions"] for m in manifests),
        "demonstrator": sorted({str(m.get("demonstrator")) for m in manifests}),
        "paths": [str(p) for p in paths],
    }
    return train, torch.cat(vals) if len(vals) > 1 else vals[0], manifest


def _without_scenarios(loaded, names: list[str]):
    """`loaded` (envs.dataset.LoadedDataset) without the transitions of episodes of scenarios `names`."""
    index = loaded.manifest.get("episode_index") or []
    dropped = torch.tensor(sorted(e["episode"] for e in index if e["scenario"] in set(names)), dtype=torch.long)

    def keep(td):
        return td[~torch.isin(td["episode"], dropped)]

    gone = set(dropped.tolist())
    return dataclasses.replace(loaded, train=keep(loaded.train), val=keep(loaded.val),
                               train_episodes=[e for e in loaded.train_episodes if e not in gone],
                               val_episodes=[e for e in loaded.val_episodes if e not in gone])


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int) -> list[torch.Tensor]:
    """The batches of epoch `epoch`: a permutation drawn from a generator seeded by (seed, epoch)."""
    g = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return list(torch.randperm(n, generator=g).split(batch_size))

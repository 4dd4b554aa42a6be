"""Logged-trajectory datasets: writing, BC targets, validated loading.

Format (docs/dataset.md has the full description): a folder holding a memory-mapped TensorDict
(TorchRL's TED layout, batch [N] transitions, episodes stored back to back) and `manifest.json`.

- `add_bc_targets(episode)` computes the behaviour-cloning targets of one episode from its
  logged episode facts (`ego_world`, `agents_world`, `agent_ids`).
- `write_dataset(out, episodes, manifest)` writes episodes into the format atomically (temp
  folder + rename), with sizes and sha256 of every file; users call it for their own logs.
- `load_dataset(path, ...)` validates and splits train/validation by episode; every problem a
  user can cause raises `DatasetError` naming the file or field.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict, TensorDictBase

from expertad.contract import NUM_ACTIONS, key_name
from expertad.errors import InputError

SCHEMA_VERSION = 1
MANIFEST = "manifest.json"
HORIZONS = (1, 2, 3)  # [policy steps] = 1 s, 2 s, 3 s at 1 Hz (docs/CONTRACTS.md)

# Keys every episode must carry (obs keys are whatever the env logged; these are what targets use).
REQUIRED_KEYS = ("action", "ego_world", "agents_world", "agent_ids", ("next", "ego_world"), ("next", "agents_world"),
                 ("next", "agent_ids"), ("next", "reward"), ("next", "done"), ("next", "terminated"), ("next", "truncated"))


class DatasetError(InputError):
    """A dataset on disk is missing, incomplete, corrupted or does not match what is expected."""


def _to_ego_frame(points: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """World points [..., 2] into the ego frame of `pose` (x, y, heading) broadcast over [...].

    Same frame as the observation (envs.observation.geometry.EgoFrame): x forward, y to the ego's left;
    highway-env's world y axis is drawn downwards, hence the sign of the second component.
    """
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    d = points - pose[..., :2]
    return torch.stack([d[..., 0] * c + d[..., 1] * s, d[..., 0] * s - d[..., 1] * c], dim=-1)


def add_bc_targets(episode: TensorDictBase, episode_id: int) -> TensorDictBase:
    """Add `future_ego` [T,3,2], `future_ego_mask` [T,3], `future_agents` [T,K,3,2],
    `future_agents_mask` [T,K,3] and `episode` [T] to one episode of T transitions.

    Positions at t+h come from the logged `ego_world` (t+h < T) or `("next","ego_world")` of the
    last step (t+h == T). Beyond the end of the episode the last logged position is held and the
    mask is False. Agents are matched across time by `agent_ids`; an agent that is not among the
    K logged slots at t+h (or a slot that is empty at t) is masked out with zero positions.
    """
    for key in REQUIRED_KEYS:
        if key not in episode.keys(include_nested=True):
            raise DatasetError(f"episode {episode_id}: missing field {key_name(key)!r}")
    T = episode.batch_size[0]
    ego = torch.cat([episode["ego_world"], episode["next", "ego_world"][-1:]]).to(torch.float64)  # [T+1, 3]
    agents = torch.cat([episode["agents_world"], episode["next", "agents_world"][-1:]]).to(torch.float64)  # [T+1,K,3]
    ids = torch.cat([episode["agent_ids"], episode["next", "agent_ids"][-1:]])  # [T+1, K]
    K = ids.shape[-1]
    t = torch.arange(T)
    future_ego = torch.zeros(T, len(HORIZONS), 2, dtype=torch.float64)
    ego_mask = torch.zeros(T, len(HORIZONS), dtype=torch.bool)
    fut_agents = torch.zeros(T, K, len(HORIZONS), 2, dtype=torch.float64)
    agents_mask = torch.zeros(T, K, len(HORIZONS), dtype=torch.bool)
    for j, h in enumerate(HORIZONS):
        idx = torch.clamp(t + h, max=T)
        future_ego[:, j] = _to_ego_frame(ego[idx, :2], ego[t])
        ego_mask[:, j] = (t + h) <= T
        # match[t, k, k'] = the agent in slot k at t is in slot k' at t+h
        match = (ids[t][:, :, None] == ids[idx][:, None, :]) & (ids[t][:, :, None] >= 0)
        found = match.any(-1) & ego_mask[:, j : j + 1]
        slot = match.to(torch.int64).argmax(-1)  # [T, K]
        pos = torch.gather(agents[idx][..., :2], 1, slot[..., None].expand(T, K, 2))  # [T,K,2] world
        local = _to_ego_frame(pos, ego[t][:, None, :])
        fut_agents[:, :, j] = torch.where(found[..., None], local, torch.zeros_like(local))
        agents_mask[:, :, j] = found
    episode.set("future_ego", future_ego.to(torch.float32))
    episode.set("future_ego_mask", ego_mask)
    episode.set("future_agents", fut_agents.to(torch.float32))
    episode.set("future_agents_mask", agents_mask)
    episode.set("episode", torch.full((T,), int(episode_id), dtype=torch.int64))
    return episode


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _file_table(root: Path) -> dict[str, dict[str, Any]]:
    table = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.name != MANIFEST:
            table[p.relative_to(root).as_posix()] = {"size": p.stat().st_size, "sha256": _sha256(p)}
    return table


def episode_stats(episodes: Iterable[TensorDictBase]) -> dict[str, float]:
    """collision_rate, mean_return, mean_speed (of the per-episode mean) over episodes."""
    crashed, returns, speeds = [], [], []
    for ep in episodes:
        crashed.append(bool(ep["next", "crashed"].any()) if ("next", "crashed") in ep.keys(True) else False)
        returns.append(float(ep["next", "reward"].sum()))
        speeds.append(float(ep["next", "speed"].float().mean()) if ("next", "speed") in ep.keys(True) else float("nan"))
    n = len(returns)
    return {
        "episodes": n,
        "collision_rate": float(np.mean(crashed)) if n else float("nan"),
        "mean_return": float(np.mean(returns)) if n else float("nan"),
        "mean_speed": float(np.mean(speeds)) if n else float("nan"),
    }


def prepare_out(out: str | os.PathLike, force: bool = False) -> Path:
    """Refuse to overwrite a non-empty `out` unless `force`."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise DatasetError(f"output {str(out)!r} exists and is not empty; pass --force to overwrite it")
    return out


def write_dataset(
    out: str | os.PathLike,
    episodes: list[TensorDictBase],
    manifest: Mapping[str, Any] | None = None,
    *,
    force: bool = False,
    add_targets: bool = True,
    stats_by: Mapping[str, list[int]] | None = None,
) -> dict[str, Any]:
    """Write `episodes` (each a TensorDict [T_i] in the TED layout with the episode facts) as a dataset.

    The data goes into a temporary folder next to `out` that is renamed to `out` only when
    complete, so an interrupted write never leaves something that looks like a dataset.
    `manifest` adds fields (scenarios, seeds, demonstrator, ...); `stats_by` maps a group name
    (e.g. a scenario) to the indices of its episodes for per-group statistics.
    Returns the manifest written.
    """
    out = prepare_out(out, force)
    if not episodes:
        raise DatasetError("no episodes to write")
    eps = [add_bc_targets(ep.clone(), i) if add_targets else ep for i, ep in enumerate(episodes)]
    keys0 = set(eps[0].keys(True, True))
    for i, ep in enumerate(eps):
        if set(ep.keys(True, True)) != keys0:
            diff = sorted(map(key_name, set(ep.keys(True, True)) ^ keys0))
            raise DatasetError(f"episode {i} has different fields from episode 0: {diff}")
    data = torch.cat([ep.to_tensordict() if not isinstance(ep, TensorDict) else ep for ep in eps])
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        data.memmap(prefix=str(tmp / "data"))
        stats = {"overall": episode_stats(eps)}
        for name, idx in (stats_by or {}).items():
            stats[name] = episode_stats([eps[i] for i in idx])
        full = {
            "schema_version": SCHEMA_VERSION,
            "format": "torchrl-ted-memmap",
            **dict(manifest or {}),
            "episodes": len(eps),
            "transitions": int(data.batch_size[0]),
            "episode_lengths": [int(ep.batch_size[0]) for ep in eps],
            "fields": {key_name(k): {"shape": list(v.shape[1:]), "dtype": str(v.dtype).replace("torch.", "")}
                       for k, v in data.items(True, True)},
            "stats": stats,
            "files": _file_table(tmp),
        }
        with open(tmp / MANIFEST, "w") as f:
            json.dump(full, f, indent=2)
        if out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return full


@dataclass
class LoadedDataset:
    train: TensorDictBase
    val: TensorDictBase
    manifest: dict[str, Any]
    train_episodes: list[int]
    val_episodes: list[int]


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    root = Path(path)
    if not root.is_dir():
        raise DatasetError(f"dataset folder {str(root)!r} does not exist")
    mpath = root / MANIFEST
    if not mpath.is_file():
        raise DatasetError(f"{str(mpath)!r} is missing: not a dataset, or an interrupted collection")
    try:
        with open(mpath) as f:
            manifest = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{str(mpath)!r} is not valid JSON ({e})") from None
    for field in ("schema_version", "episodes", "transitions", "files", "fields"):
        if field not in manifest:
            raise DatasetError(f"{str(mpath)!r} lacks the field {field!r}")
    if manifest["schema_version"] != SCHEMA_VERSION:
        raise DatasetError(
            f"{str(mpath)!r}: schema_version {manifest['schema_version']!r} is not supported (expected {SCHEMA_VERSION})"
        )
    return manifest


def load_dataset(
    path: str | os.PathLike,
    *,
    expected_shapes: Mapping[Any, tuple[int, ...]] | None = None,
    verify_checksums: bool = True,
    val_fraction: float = 0.1,
    seed: int = 0,
) -> LoadedDataset:
    """Open, validate and split a dataset by episode.

    expected_shapes: field -> per-transition shape (without the batch dim), e.g.
        {"bev": (4, 4, 32, 32), ("nav", "ref_points"): (5, 3)}; a missing field or another shape
        raises DatasetError naming the field.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise DatasetError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
    root = Path(path)
    manifest = read_manifest(root)
    for rel, info in manifest["files"].items():
        fpath = root / rel
        if not fpath.is_file():
            raise DatasetError(f"dataset file {rel!r} listed in the manifest is missing from {str(root)!r}")
        size = fpath.stat().st_size
        if size != info["size"]:
            raise DatasetError(f"dataset file {rel!r} is truncated or altered: {size} bytes, manifest says {info['size']}")
        if verify_checksums and _sha256(fpath) != info["sha256"]:
            raise DatasetError(f"dataset file {rel!r} fails its sha256 checksum (corrupted)")
    try:
        data = TensorDict.load_memmap(str(root / "data"))
    except Exception as e:  # noqa: BLE001 - anything tensordict raises means the folder is unreadable
        raise DatasetError(f"cannot read the memory-mapped data in {str(root / 'data')!r}: {e}") from None
    n = manifest["transitions"]
    if data.batch_size != torch.Size([n]):
        raise DatasetError(f"data has batch size {list(data.batch_size)}, manifest says {n} transitions")
    present = set(data.keys(True, True))
    for name, info in manifest["fields"].items():
        key = tuple(name.split(".")) if "." in name else name
        if key not in present:
            raise DatasetError(f"field {name!r} listed in the manifest is missing from the data")
        if list(data.get(key).shape[1:]) != info["shape"]:
            raise DatasetError(f"field {name!r} has shape {list(data.get(key).shape[1:])}, manifest says {info['shape']}")
    for key, shape in (expected_shapes or {}).items():
        if key not in present:
            raise DatasetError(f"field {key_name(key)!r} expected by the model is missing from the dataset")
        got = tuple(data.get(key).shape[1:])
        if got != tuple(shape):
            raise DatasetError(f"field {key_name(key)!r} has shape {list(got)}, the model expects {list(shape)}")
    if "episode" not in present:
        raise DatasetError("field 'episode' (episode id per transition) is missing")
    episode = data.get("episode")
    ids = torch.unique(episode)
    if len(ids) != manifest["episodes"]:
        raise DatasetError(f"data holds {len(ids)} episodes, manifest says {manifest['episodes']}")
    g = torch.Generator().manual_seed(seed)
    perm = ids[torch.randperm(len(ids), generator=g)]
    n_val = int(round(val_fraction * len(ids)))
    if val_fraction > 0 and len(ids) > 1:
        n_val = max(1, min(n_val, len(ids) - 1))
    val_ids = perm[:n_val]
    in_val = torch.isin(episode, val_ids)
    return LoadedDataset(
        train=data[~in_val],
        val=data[in_val],
        manifest=manifest,
        train_episodes=sorted(int(i) for i in perm[n_val:]),
        val_episodes=sorted(int(i) for i in val_ids),
    )


# ---------------------------------------------------------------------------------------------- Minari
# Minari (Farama's offline-RL format) stores an episode as observations [T+1] (the reset
# observation, then the one after every step), actions / rewards / terminations / truncations [T],
# and infos [T+1] (the reset info, then every step's). Our TED transition t holds the observation
# and facts of step t at the root and those of t+1 under "next"; the mapping is:
#   observation keys / facts (keys at the root and under "next"): root[0..T-1] + next[T-1]  -> [T+1]
#   ("next", "reward") -> rewards, ("next", "terminated") -> terminations, ("next", "truncated") ->
#   truncations, action -> actions;
#   other per-transition fields (expert_action; next-only: env_reward, collision_penalty, done, ...):
#   infos["step"][key] / infos["next"][key] [T+1], with the step's value at index t ("step") or
#   t+1 ("next"), the unused end padded with a copy of its neighbour.
# The BC targets and `episode` ids are not exported: import recomputes them (write_dataset).
MINARI_OBSERVATION_KEYS = ("bev", "agents", "map", "ego", "nav")
_NOT_EXPORTED = ("episode", "future_ego", "future_ego_mask", "future_agents", "future_agents_mask")


def _minari():
    # Imported here: minari is an optional extra (.[minari]) that only these two functions need.
    try:
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as err:
        raise DatasetError(f"Minari import/export needs the minari package with h5py "
                           f"(pip install -e '.[minari]'): {err}") from None
    return minari, EpisodeBuffer


def _episodes(data: TensorDictBase) -> list[TensorDictBase]:
    ids = data.get("episode")
    return [data[ids == i] for i in torch.unique(ids)]


def _nested_numpy(td: TensorDictBase) -> dict[str, Any]:
    return {k: _nested_numpy(v) if isinstance(v, TensorDictBase) else v.numpy() for k, v in td.items()}


def export_minari(path: str | os.PathLike, dataset_id: str, *, author: str | None = None,
                  description: str | None = None):
    """Write the dataset at `path` as the local Minari dataset `dataset_id` (under
    $MINARI_DATASETS_PATH, default ~/.minari/datasets); returns the MinariDataset."""
    minari, EpisodeBuffer = _minari()
    ds = load_dataset(path, val_fraction=0.0)
    manifest = ds.manifest
    buffers = []
    for i, ep in enumerate(_episodes(ds.train)):
        nxt = ep.get("next")
        root_keys = {k for k in ep.keys() if k not in ("next", *_NOT_EXPORTED)}
        state = sorted(k for k in root_keys if k in nxt.keys())  # observation keys and facts
        obs = torch.cat([ep.select(*MINARI_OBSERVATION_KEYS), nxt.select(*MINARI_OBSERVATION_KEYS)[-1:]])
        infos = {k: torch.cat([ep.get(k), nxt.get(k)[-1:]]).numpy() for k in state if k not in MINARI_OBSERVATION_KEYS}
        infos["step"] = {k: torch.cat([ep.get(k), ep.get(k)[-1:]]).numpy()  # per-step, at t
                         for k in sorted(root_keys - set(state) - {"action"})}
        infos["next"] = {k: torch.cat([nxt.get(k)[:1], nxt.get(k)]).numpy()  # at t+1
                         for k in sorted(set(nxt.keys()) - set(state) - {"reward", "terminated", "truncated"})}
        seed = None
        index = manifest.get("episode_index")
        if index and i < len(index):
            seed = index[i].get("seed")
        buffers.append(EpisodeBuffer(
            id=i, seed=seed, observations=_nested_numpy(obs.to_tensordict()),
            actions=ep.get("action").numpy(), rewards=nxt.get("reward").reshape(-1).numpy(),
            terminations=nxt.get("terminated").reshape(-1).numpy(),
            truncations=nxt.get("truncated").reshape(-1).numpy(), infos=infos))
    return minari.create_dataset_from_buffers(
        dataset_id, buffers, observation_space=_space_of(ds.train.select(*MINARI_OBSERVATION_KEYS)), action_space=spaces.Discrete(NUM_ACTIONS),
        algorithm_name=str(manifest.get("demonstrator", "unknown")), author=author,
        description=description or f"expertad dataset {Path(path).name}: {manifest['episodes']} episodes",
        data_format="hdf5")


def _space_of(td: TensorDictBase) -> spaces.Dict:
    """A gymnasium Dict space matching the observation fields of `td` (unbounded float32 boxes)."""
    return spaces.Dict({k: _space_of(v) if isinstance(v, TensorDictBase) else
                        spaces.Box(-np.inf, np.inf, shape=tuple(v.shape[1:]), dtype=np.float32)
                        for k, v in td.items()})


def import_minari(dataset_id: str, out: str | os.PathLike, *, force: bool = False,
                  manifest: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write the local Minari dataset `dataset_id` (exported by export_minari, or any Minari
    dataset with our observation dict and facts in its infos) as an expertad dataset at `out`."""
    minari, _ = _minari()
    try:
        mds = minari.load_dataset(dataset_id)
    except Exception as err:  # noqa: BLE001 - minari raises plain errors for unknown / broken ids
        raise DatasetError(f"cannot load Minari dataset {dataset_id!r}: {err}") from None
    episodes = []
    for ep in mds.iterate_episodes():
        T = len(ep.actions)
        obs = TensorDict(_as_tensors(ep.observations), batch_size=[T + 1])
        td = obs[:-1].clone()
        nxt = obs[1:].clone()
        infos = dict(ep.infos or {})
        for k, v in infos.pop("step", {}).items():
            td.set(k, torch.as_tensor(np.asarray(v))[:-1])
        for k, v in infos.pop("next", {}).items():
            nxt.set(k, torch.as_tensor(np.asarray(v))[1:])
        for k, v in infos.items():
            v = torch.as_tensor(np.asarray(v))
            td.set(k, v[:-1])
            nxt.set(k, v[1:])
        td.set("action", torch.as_tensor(np.asarray(ep.actions)))
        nxt.set("reward", torch.as_tensor(np.asarray(ep.rewards), dtype=torch.float32).reshape(T, 1))
        nxt.set("terminated", torch.as_tensor(np.asarray(ep.terminations)).reshape(T, 1))
        nxt.set("truncated", torch.as_tensor(np.asarray(ep.truncations)).reshape(T, 1))
        if "done" not in nxt.keys():
            nxt.set("done", nxt.get("terminated") | nxt.get("truncated"))
        td.set("next", nxt)
        episodes.append(td)
    return write_dataset(out, episodes, {"minari_dataset_id": dataset_id, **dict(manifest or {})}, force=force)


def _as_tensors(tree: Any) -> Any:
    if isinstance(tree, dict):
        return {k: _as_tensors(v) for k, v in tree.items()}
    return torch.as_tensor(np.asarray(tree))

"""Factories and helpers of the behaviour-cloning trainer (`trainers/bc.py` reads top to bottom).

- `validate_bc_config`: every user-settable value checked before any heavy work.
- `make_bc_data`: the dataset (collected on first use when `data.path` is null), validated against
  the model's observation shapes, turned into the training view `BC_KEYS`.
- `bc_loss`: action cross-entropy + waypoint L2 (masked) + alpha_4 switch loss (+ value warm start).
- `epoch_batches`: the data order of an epoch, a pure function of (seed, epoch), so a resumed run
  visits the same batches as an uninterrupted one.
- `dagger_rollouts`: learner roll-outs labelled by the demonstrator (`expert_action`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase

from policies import OBS_KEYS

__all__ = [
    "BC_KEYS",
    "validate_bc_config",
    "returns_to_go",
    "bc_view",
    "BCData",
    "make_bc_data",
    "ensure_default_dataset",
    "epoch_batches",
    "bc_loss",
    "dagger_rollouts",
    "make_logger",
]

# The training view: observation keys + targets. Datasets and DAgger roll-outs are both turned into it.
TARGET_KEYS = ("action", "future_ego", "future_ego_mask", "future_agents", "future_agents_mask", "return_to_go",
               "episode")
BC_KEYS = tuple(OBS_KEYS) + TARGET_KEYS


# ---------------------------------------------------------------------------------------------
# Config validation


def _get(cfg, dotted: str):
    node = cfg
    for part in dotted.split("."):
        node = node[part]
    return node


def validate_bc_config(cfg) -> None:
    """ValueError naming the offending value and what was expected; also validates the model config."""

    def bad(name: str, expected: str):
        raise ValueError(f"bc config: {name}={_get(cfg, name)!r}, expected {expected}")

    def number(name: str) -> float:
        v = _get(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            bad(name, "a finite number")
        return float(v)

    def integer(name: str) -> int:
        v = _get(cfg, name)
        if isinstance(v, bool) or not isinstance(v, int):
            bad(name, "an integer")
        return int(v)

    def integer_at_least(name: str, low: int, expected: str | None = None) -> None:
        if integer(name) < low:
            bad(name, expected or f"an integer >= {low}")

    if number("optim.lr") <= 0:
        bad("optim.lr", "a number > 0")
    if number("optim.weight_decay") < 0:
        bad("optim.weight_decay", "a number >= 0")
    integer_at_least("train.batch_size", 1)
    integer_at_least("train.epochs", 0)
    if number("train.grad_clip") < 0:
        bad("train.grad_clip", "a number >= 0 (0 = off)")
    integer_at_least("train.num_threads", 0, "an integer >= 0 (0 = leave as is)")
    integer("seed")
    for name in ("loss.action", "loss.waypoint", "loss.switch", "loss.value"):
        if number(name) < 0:
            bad(name, "a weight >= 0")
    if not 0 <= number("loss.gamma") <= 1:
        bad("loss.gamma", "a discount in [0, 1]")
    if not 0 < number("data.val_fraction") < 1:
        bad("data.val_fraction", "a share in (0, 1)")
    integer_at_least("dagger.rounds", 0)
    if cfg.dagger.rounds > 0:
        integer_at_least("dagger.episodes", 1)
        integer_at_least("dagger.epochs", 1)
        integer_at_least("dagger.max_steps", 1)
        integer_at_least("dagger.repeat", 1)
        if not list(cfg.dagger.scenarios):
            bad("dagger.scenarios", "a non-empty list of scenario names")
        from envs.scenarios import get_scenario

        for name in cfg.dagger.scenarios:
            get_scenario(name)
    if cfg.data.path is None:
        from envs.scenarios import get_scenario

        for name in cfg.data.default.scenarios:
            get_scenario(name)
        integer_at_least("data.default.episodes", 2, "an integer >= 2 (episodes are split into train and validation)")
        integer_at_least("data.default.workers", 1)
    if cfg.logger.backend not in ("csv", "tensorboard", "none"):
        bad("logger.backend", "'csv', 'tensorboard' or 'none'")
    if cfg.logger.backend == "tensorboard":
        import importlib.util

        if importlib.util.find_spec("tensorboard") is None:
            bad("logger.backend", "'csv' or 'none' here: the tensorboard package is not installed "
                "(pip install tensorboard)")
    from policies.models import model_config

    model_config(cfg.model)  # ModelConfig validation: names the field and the expectation


# ---------------------------------------------------------------------------------------------
# Data


def returns_to_go(reward: torch.Tensor, episode: torch.Tensor, gamma: float) -> torch.Tensor:
    """Discounted return-to-go within each episode: R_t = r_t + gamma R_{t+1}, R = 0 past the episode end.

    reward [N] (or [N, 1]), episode [N] ids, episodes stored back to back in time order. Returns [N].
    Logged episodes that were truncated are not bootstrapped (the logs hold no value estimate).
    """
    r = reward.reshape(-1).double()
    ep = episode.reshape(-1)
    out = torch.zeros_like(r)
    running = 0.0
    for i in range(r.numel() - 1, -1, -1):
        if i == r.numel() - 1 or ep[i] != ep[i + 1]:
            running = 0.0
        running = float(r[i]) + gamma * running
        out[i] = running
    return out.float()


def bc_view(td: TensorDictBase, gamma: float, *, action_key: str = "action") -> TensorDict:
    """The training view (BC_KEYS) of a TED-layout TensorDict [N] with BC targets.

    The logged action always counts as available: a sample whose mask excludes its own logged action
    (which would give an infinite cross-entropy) gets that action unmasked.
    """
    n = td.batch_size[0]
    out = TensorDict({}, batch_size=[n])
    for key in OBS_KEYS:
        out.set(key, td.get(key).clone())
    action = td.get(action_key).reshape(n).long()
    if ((action < 0) | (action >= out["action_mask"].shape[-1])).any():
        bad = action[(action < 0) | (action >= out["action_mask"].shape[-1])][0]
        raise ValueError(f"logged {action_key}={int(bad)} outside 0..{out['action_mask'].shape[-1] - 1}")
    mask = out["action_mask"].clone()
    mask[torch.arange(n), action] = True
    out.set("action_mask", mask)
    out.set("action", action)
    for key in ("future_ego", "future_ego_mask", "future_agents", "future_agents_mask", "episode"):
        out.set(key, td.get(key).clone())
    out.set("return_to_go", returns_to_go(td.get(("next", "reward")), td.get("episode"), gamma))
    return out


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
    """The embedded default demo dataset (highway + merge, a few episodes), collected on first use."""
    out = Path(cfg.data.default.out)
    if (out / "manifest.json").is_file():
        return out
    from envs.collect import collect

    d = cfg.data.default
    print(f"[bc] no data.path given: collecting the default demo dataset into {out} "
          f"({', '.join(d.scenarios)}, {d.episodes} episodes each)")
    collect(list(d.scenarios), episodes=int(d.episodes), seed=int(d.seed), out=str(out), workers=int(d.workers))
    return out


def _data_paths(cfg) -> list[Path]:
    path = cfg.data.path
    if path is None:
        return [ensure_default_dataset(cfg)]
    if isinstance(path, str):
        return [Path(path)]
    paths = [Path(str(p)) for p in path]
    if not paths:
        raise ValueError("bc config: data.path=[], expected a dataset folder or a non-empty list of them")
    return paths


def make_bc_data(cfg, obs_shapes: Mapping) -> tuple[BCData, TensorDict, dict[str, Any]]:
    """(train BCData, validation view, manifest) for cfg.data; DatasetError / ValueError before heavy work.

    `data.path` is one dataset folder or a list of them (each split by episode on its own, then joined).
    """
    from envs.dataset import DatasetError, load_dataset, read_manifest

    paths = _data_paths(cfg)
    manifests = [read_manifest(p) for p in paths]  # fast checks (folder, manifest, schema) before hashing
    gamma = float(cfg.loss.gamma)
    train, vals = BCData(), []
    for path in paths:
        loaded = load_dataset(path, expected_shapes=dict(obs_shapes), verify_checksums=bool(cfg.data.verify_checksums),
                              val_fraction=float(cfg.data.val_fraction), seed=int(cfg.seed))
        for key in TARGET_KEYS:
            if key != "return_to_go" and key not in loaded.train.keys(True):
                raise DatasetError(f"{path}: field {key!r} (BC target) is missing from the dataset")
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


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int) -> list[torch.Tensor]:
    """The batches of epoch `epoch`: a permutation drawn from a generator seeded by (seed, epoch)."""
    g = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return list(torch.randperm(n, generator=g).split(batch_size))


# ---------------------------------------------------------------------------------------------
# Loss


def bc_loss(out: TensorDictBase, batch: TensorDictBase, weights: Mapping[str, float]) -> tuple[torch.Tensor, dict]:
    """L = w_a CE(logits, action) + w_w L2(waypoints, future_ego | mask) + alpha_4 L_switch + w_v MSE(V, RTG).

    The waypoint term is the mean Euclidean distance [m] over the (sample, horizon) pairs whose logged
    future exists (`future_ego_mask`). The switch loss (paper Eq. L_switch = N sum_i f_i P_i) is used
    when the model writes routing outputs. Returns (total, parts) with parts detached for logging.
    """
    from expertad.functional import switch_loss

    ce = F.cross_entropy(out["logits"], batch["action"])
    dist = ((out["waypoints"] - batch["future_ego"]).pow(2).sum(-1) + 1e-6).sqrt()  # [B, H]
    mask = batch["future_ego_mask"].to(dist.dtype)
    l2 = (dist * mask).sum() / mask.sum().clamp_min(1.0)
    total = weights["action"] * ce + weights["waypoint"] * l2
    parts = {"ce": ce.detach(), "l2": l2.detach()}
    if "router_probs" in out.keys():
        sw = switch_loss(out["router_probs"], out["expert_mask"])
        total = total + weights["switch"] * sw
        parts["switch"] = sw.detach()
    if weights.get("value", 0) > 0:
        value = F.mse_loss(out["state_value"].reshape(-1), batch["return_to_go"].reshape(-1))
        total = total + weights["value"] * value
        parts["value"] = value.detach()
    parts["loss"] = total.detach()
    return total, parts


# ---------------------------------------------------------------------------------------------
# Environment interaction: DAgger and the closed-loop check


def _episode_rollout(env, policy, max_steps: int) -> TensorDictBase:
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(max_steps, policy=policy, break_when_any_done=True)


def dagger_rollouts(actor, scenarios: Iterable[str], episodes: int, seed: int, max_steps: int, gamma: float,
                    first_episode_id: int) -> tuple[TensorDict, dict[str, float]]:
    """Roll the learner out (deterministic) and label every visited state with `expert_action`.

    Targets of a visited state: `action` = the demonstrator's choice there. The waypoint targets are
    the roll-out's own future ego positions (envs.dataset.add_bc_targets) but are kept only where the
    learner did what the demonstrator would have done (elsewhere the logged future is the learner's,
    not the teacher's, so `future_ego_mask` is False there). Returns (training view, stats).
    """
    from envs import make_env
    from envs.dataset import add_bc_targets

    views, crashes, agree, steps = [], 0, 0, 0
    ep_id = first_episode_id
    was_training = actor.training
    actor.eval()
    try:
        for s_i, name in enumerate(scenarios):
            for e in range(episodes):
                env = make_env(name, seed=int(seed) + 1000 * s_i + e, expert_labels=True)
                try:
                    roll = _episode_rollout(env, actor, max_steps)
                finally:
                    env.close()
                learner_action = roll["action"].reshape(-1).clone()
                expert_action = roll["expert_action"].clone()  # int64 [T], one scalar per step
                roll.set("action", expert_action)
                roll = add_bc_targets(roll, ep_id)
                same = learner_action == expert_action
                roll.set("future_ego_mask", roll["future_ego_mask"] & same[:, None])
                views.append(bc_view(roll, gamma))
                crashes += int(roll["next", "crashed"].any())
                agree += int(same.sum())
                steps += int(same.numel())
                ep_id += 1
    finally:
        actor.train(was_training)
    n_eps = max(1, len(views))
    return torch.cat(views), {"episodes": len(views), "transitions": steps, "collision_rate": crashes / n_eps,
                              "expert_agreement": agree / max(1, steps)}


# ---------------------------------------------------------------------------------------------
# Logging


def make_logger(cfg, run_dir: Path):
    """torchrl logger (CSVLogger by default, TensorBoard optional) under RUN_DIR/logs, or None."""
    backend = cfg.logger.backend
    if backend == "none":
        return None
    from torchrl.record.loggers import get_logger

    return get_logger(backend, logger_name=str(run_dir / "logs"), experiment_name=str(cfg.logger.exp_name))


class Timer:
    """Named timing sections, logged as time/<name>."""

    def __init__(self):
        self.totals: dict[str, float] = {}

    def section(self, name: str):
        timer = self

        class _S:
            def __enter__(self):
                self.t0 = time.perf_counter()

            def __exit__(self, *exc):
                timer.totals[name] = timer.totals.get(name, 0.0) + time.perf_counter() - self.t0

        return _S()

    def pop(self) -> dict[str, float]:
        out, self.totals = self.totals, {}
        return out

"""DAgger (Ross et al. 2011): roll the learner out, label the states it visits with the demonstrator.

Each round's labelled states are saved as a file of plain tensors (`save_part`, atomic) and read
back with `torch.load(weights_only=True)` (`load_part`) when a run resumes.
"""

from __future__ import annotations

import os
from typing import Iterable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from envs import make_env
from envs.dataset import add_bc_targets
from policies.checkpoint import CheckpointError, atomic_torch_save, load_tensor_file
from trainers.objectives.bc import bc_view

__all__ = ["dagger_rollouts", "save_part", "load_part"]


def _episode_rollout(env, policy, max_steps: int) -> TensorDictBase:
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


def save_part(part: TensorDictBase, path: str | os.PathLike) -> None:
    """One round's training view as {"batch_size": [N], "tensors": nested dict of tensors}, atomically."""
    atomic_torch_save({"batch_size": list(part.batch_size), "tensors": part.to_dict()}, path)


def load_part(path: str | os.PathLike) -> TensorDict:
    """A part written by save_part, read with weights_only=True."""
    payload = load_tensor_file(path, what="DAgger part")
    if not isinstance(payload, dict) or set(payload) != {"batch_size", "tensors"}:
        raise CheckpointError(f"{path}: not a DAgger part (expected the keys batch_size and tensors)")
    return TensorDict(payload["tensors"], batch_size=payload["batch_size"])

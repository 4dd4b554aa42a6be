"""DAgger (Ross et al. 2011): roll the learner out, label the states it visits with the demonstrator.

The roll-outs of a round run in this process (the default), on a pool of spawned processes
(`workers` > 1) or as Ray tasks (`backend="ray"`, a local Ray of `workers` CPUs or the cluster at
`ray_address`), through envs.parallel.map_tasks; each episode is `dagger_episodes.labelled_episode`
whatever the backend, so the aggregate is the same.

Each round's labelled states are saved as a file of plain tensors (`save_part`, atomic) and read
back with `torch.load(weights_only=True)` (`load_part`) when a run resumes.
"""

from __future__ import annotations

import os
from typing import Iterable

import torch
from tensordict import TensorDict, TensorDictBase

from envs.parallel import check_backend, map_tasks
from policies.checkpoint import CheckpointError, atomic_torch_save, load_tensor_file
from trainers.imitation.dagger_episodes import actor_payload, labelled_episode, one_thread, remote_episode, unpack_view

__all__ = ["dagger_rollouts", "save_part", "load_part"]


def dagger_rollouts(actor, scenarios: Iterable[str], episodes: int, seed: int, max_steps: int, gamma: float,
                    first_episode_id: int, *, backend: str = "local", workers: int = 1,
                    ray_address: str = "", demonstrator: str = "teacher") -> tuple[TensorDict, dict[str, float]]:
    """Roll the learner out (deterministic) and label every visited state with `expert_action`.

    Targets of a visited state: `action` = the demonstrator's choice there. The waypoint targets are
    the roll-out's own future ego positions (envs.dataset.add_bc_targets) but are kept only where the
    learner did what the demonstrator would have done (elsewhere the logged future is the learner's,
    not the teacher's, so `future_ego_mask` is False there). `demonstrator`: the labelling kind
    (envs.demonstrator.make_demonstrator; "teacher" = each scenario's teacher). Returns (training view, stats).
    Episode e of scenario i has env seed `seed + 1000 i + e`; the episode ids count up from
    `first_episode_id` in that order, whatever the backend.
    """
    check_backend(backend, workers)
    tasks = [(name, int(seed) + 1000 * s_i + e, first_episode_id + s_i * episodes + e, int(max_steps), float(gamma),
              str(demonstrator)) for s_i, name in enumerate(scenarios) for e in range(episodes)]
    labelled = []
    was_training = actor.training
    actor.eval()
    try:
        if backend == "local" and workers == 1:  # in this process, one episode after the other
            for name, env_seed, ep_id, _, _, kind in tasks:
                labelled.append(labelled_episode(actor, name, env_seed, max_steps, gamma, ep_id, kind))
        else:
            for packed, facts in map_tasks(remote_episode, tasks, backend=backend, workers=workers,
                                           ray_address=ray_address, shared=actor_payload(actor), setup=one_thread):
                labelled.append((unpack_view(packed), facts))
    finally:
        actor.train(was_training)
    views = [view for view, _ in labelled]
    crashes = sum(facts["crashed"] for _, facts in labelled)
    agree = sum(facts["agree"] for _, facts in labelled)
    steps = sum(facts["steps"] for _, facts in labelled)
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

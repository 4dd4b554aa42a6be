"""One DAgger episode: roll the learner out, label its states with the demonstrator, in or out of process.

`labelled_episode` is what every backend runs for one (scenario, seed, episode id). The roll-outs of
a round can leave this process (`trainers.imitation.dagger.dagger_rollouts` with workers > 1 or
backend ray, through envs.parallel.map_tasks): the workers get the actor as `actor_payload` (its
model config and weights as numpy arrays, sent once per worker), rebuild it with the policies'
factory, and send each labelled episode back as numpy arrays (`remote_episode`), so the aggregate is
the one the sequential roll-outs give.
"""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from envs import make_env
from envs.dataset import add_bc_targets
from envs.observation import ObservationConfig
from policies import core_of, make_actor_critic_from_config, model_of, obs_shapes_of_config
from policies.models import model_config
from trainers.objectives.bc import bc_view

__all__ = ["episode_rollout", "labelled_episode", "actor_payload", "remote_episode", "one_thread",
           "pack_view", "unpack_view"]

# An episode's training view as it crosses a process boundary: (batch size, [(key, array), ...]).
PackedView = tuple[tuple[int, ...], list[tuple[tuple[str, ...], np.ndarray]]]


def episode_rollout(env, policy, max_steps: int) -> TensorDictBase:
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(max_steps, policy=policy, break_when_any_done=True)


def labelled_episode(actor, scenario: str, seed: int, max_steps: int, gamma: float,
                     episode_id: int, demonstrator: str = "teacher") -> tuple[TensorDict, dict[str, int]]:
    """(training view, {"crashed", "agree", "steps"}) of one deterministic roll-out of `actor` (in
    eval mode) on `scenario` with env seed `seed`, labelled by the `demonstrator` kind
    (envs.demonstrator.make_demonstrator); targets as in `dagger_rollouts`."""
    obs_config = ObservationConfig.from_shapes(obs_shapes_of_config(core_of(actor).model_config))  # what it reads
    env = make_env(scenario, seed=int(seed), expert_labels=True, demonstrator=demonstrator, obs_config=obs_config)
    try:
        roll = episode_rollout(env, actor, max_steps)
    finally:
        env.close()
    learner_action = roll["action"].reshape(-1).clone()
    expert_action = roll["expert_action"].clone()  # int64 [T], one scalar per step
    roll.set("action", expert_action)
    roll = add_bc_targets(roll, episode_id)
    same = learner_action == expert_action
    roll.set("future_ego_mask", roll["future_ego_mask"] & same[:, None])
    facts = {"crashed": int(roll["next", "crashed"].any()), "agree": int(same.sum()), "steps": int(same.numel())}
    return bc_view(roll, gamma), facts


def pack_view(td: TensorDictBase) -> PackedView:
    """`td` as numpy copies of its leaves (plain data for any process boundary)."""
    return tuple(td.batch_size), [(key if isinstance(key, tuple) else (key,), value.detach().cpu().numpy().copy())
                                  for key, value in td.items(include_nested=True, leaves_only=True)]


def unpack_view(packed: PackedView) -> TensorDict:
    batch_size, leaves = packed
    td = TensorDict({}, batch_size=list(batch_size))
    for key, array in leaves:
        td.set(key, torch.from_numpy(np.array(array, copy=True)))  # Ray's arrays are read-only
    return td


def actor_payload(actor) -> dict[str, Any]:
    """What a worker needs to rebuild `actor`: the model config and the weights as numpy arrays (a
    fresh key per call, so a worker rebuilds once per round, not once per episode)."""
    state = {name: value.detach().cpu().numpy().copy() for name, value in model_of(actor).state_dict().items()}
    return {"key": uuid.uuid4().hex, "model_cfg": core_of(actor).model_config.to_dict(), "state": state}


_ACTORS: dict[str, Any] = {}  # per worker process: the actor of the latest payload


def _actor_of(payload: dict[str, Any]):
    key = payload["key"]
    if key not in _ACTORS:
        config = model_config(payload["model_cfg"])
        actor, _critic = make_actor_critic_from_config(config.to_dict(), obs_shapes_of_config(config))
        model_of(actor).load_state_dict({k: torch.from_numpy(np.array(v, copy=True))
                                         for k, v in payload["state"].items()})
        actor.eval()
        _ACTORS.clear()
        _ACTORS[key] = actor
    return _ACTORS[key]


def remote_episode(task: tuple[str, int, int, int, float, str],
                   payload: dict[str, Any]) -> tuple[PackedView, dict[str, int]]:
    """`labelled_episode` in a worker: task (scenario, seed, episode id, max_steps, gamma, demonstrator)."""
    scenario, seed, episode_id, max_steps, gamma, demonstrator = task
    view, facts = labelled_episode(_actor_of(payload), scenario, seed, max_steps, gamma, episode_id, demonstrator)
    return pack_view(view), facts


def one_thread() -> None:
    """Worker setup: one torch thread (the workers are the parallelism)."""
    torch.set_num_threads(1)

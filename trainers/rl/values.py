"""Values for GAE in one model pass over the batch's distinct observations.

Stock `GAE(value_network=critic)` runs the critic on the root observations [*B, T] and again on the
`next` observations [*B, T]: 2·N trunk passes for N frames. Inside a trajectory the next observation
of step t *is* the root observation of step t + 1 (the collector's `step_mdp`), so half of that work
computes values already computed. `write_gae_values` runs the critic once on

    the N root observations  +  the next observations that differ from the following root
                                 (episode ends, resets, the last step of every row)

and writes `state_value` at the root and in `next`, the two keys `GAE(value_network=None)` reads.
Which next observations are new is decided by comparing the tensors, not by reading `done` flags,
so a reset, a truncation or a batch boundary can never be mistaken for a continuation. The values
are the critic's on the same observations, so the advantages equal the stock ones (to float
rounding: the rows are evaluated in a different batch).

The root values need no pass at all when the batch already holds them: the actor's one model pass
during collection computes the value beside the logits and files it under `ACTOR_VALUE_KEY`, with
the weights the update starts from when the collection is synchronous (the trainer pushes its
weights before the next batch is collected). `root_values` hands them in, and the critic runs on
the new next observations only (a few per batch), as SB3's `RolloutBuffer` keeps the values of its
roll-out and evaluates only the last observation (Raffin et al. 2021, stable-baselines3
`OnPolicyAlgorithm.collect_rollouts`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from expertad.contract import OBS_KEYS

__all__ = ["next_is_following_root", "write_gae_values"]


def next_is_following_root(data: TensorDictBase, keys=OBS_KEYS) -> torch.Tensor:
    """[*B, T] bool: True where `next` of step t equals the root observation of step t + 1 in every
    key (always False at t = T - 1, which has no following step in the batch)."""
    tdim, steps = data.batch_dims - 1, data.shape[-1]
    same = torch.zeros(data.shape, dtype=torch.bool, device=data.device)
    if steps < 2:
        return same
    following = same.narrow(tdim, 0, steps - 1)  # a view: steps 0 .. T-2
    following.fill_(True)
    for key in keys:
        root = data.get(key)
        nxt = data.get(("next",) + (key if isinstance(key, tuple) else (key,)))
        eq = nxt.narrow(tdim, 0, steps - 1) == root.narrow(tdim, 1, steps - 1)  # [*B, T-1, *F]
        following &= eq.reshape(*eq.shape[: data.batch_dims], -1).all(-1)
    return same


def write_gae_values(critic, data: TensorDictBase, value_key: str = "state_value",
                     root_values: torch.Tensor | None = None) -> int:
    """Write `value_key` at the root and in `next` of `data` [*B, T] (time last) with one critic
    call; returns the number of observations the critic ran on (N plus the new next ones).

    `root_values` [*B, T, 1]: the critic's values of the root observations, already known (the
    collection's, see the module docstring); then the critic runs on the new next ones only."""
    if data.batch_dims < 1:
        raise ValueError(f"write_gae_values: expected a batch [*B, T] with a time dimension, got {tuple(data.shape)}")
    keys = list(critic.in_keys)
    same = next_is_following_root(data, keys)  # [*B, T]
    new_next = ~same
    extra = data.get("next").select(*keys)[new_next]  # [n_new], never empty: every row's last step is new
    if root_values is None:
        roots = data.select(*keys).reshape(-1)  # [N]
        n = roots.numel()
        inputs = torch.cat([roots, extra], 0)
    else:
        if tuple(root_values.shape[: data.batch_dims]) != tuple(data.shape):
            raise ValueError(f"write_gae_values: root_values of shape {tuple(root_values.shape)} for a batch "
                             f"of shape {tuple(data.shape)}")
        n, inputs = 0, extra
    with torch.no_grad():
        values = critic(inputs.clone(False)).get(value_key)  # [n + n_new, 1]
    if root_values is None:
        root_values = values[:n].reshape(*data.shape, *values.shape[1:])
    else:  # its own tensor, not an alias of the actor's key
        root_values = root_values.detach().to(values.dtype, copy=True)
    tdim, steps = data.batch_dims - 1, data.shape[-1]
    next_values = torch.empty_like(root_values)
    if steps > 1:  # next of step t = root of step t + 1 where `same` (the rest is overwritten below)
        next_values.narrow(tdim, 0, steps - 1).copy_(root_values.narrow(tdim, 1, steps - 1))
    next_values[new_next] = values[n:]
    data.set(value_key, root_values)
    data.set(("next", value_key), next_values)
    return int(values.shape[0])

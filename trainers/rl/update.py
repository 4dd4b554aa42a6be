"""One PPO update on a collected batch: epochs x shuffled minibatches of the loss, per-group
gradient clipping, an optimiser step each. Shared by the trainer (trainers/rl/loop.py) and
`expertad-bench train`, so the benchmark times exactly the trainer's update."""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDictBase

from trainers.objectives.ppo import total_loss

__all__ = ["LOGGED_LOSS_KEYS", "ppo_epochs"]

# loss outputs averaged over the minibatches and logged as train/<key>
LOGGED_LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy", "loss_switch", "loss_kl_bc", "kl_approx",
                    "clip_fraction", "entropy", "explained_variance", "switch_loss", "kl_bc", "ESS",
                    "loss_teacher", "teacher_ce", "teacher_agreement")


def ppo_epochs(data: TensorDictBase, loss_module, optimizer: torch.optim.Optimizer, *, num_epochs: int,
               mini_batch_size: int, max_grad_norm: float,
               recompute_advantage: Callable[[TensorDictBase], TensorDictBase] | None = None) -> dict[str, float]:
    """Run the update on `data` (advantages already in it); returns the loss outputs and the
    per-group gradient norms averaged over the minibatches (`grad_norm_<group name>`).

    `recompute_advantage(data)`: recompute GAE before every epoch after the first (sota style);
    None keeps the advantages of the collection (CleanRL style)."""
    sums: dict[str, float] = {}
    count = 0
    n_frames = data.numel()
    # the loss reads the root frames and their advantages; the `next` observations (half of the
    # bytes) only feed GAE, so the minibatches are gathered without them
    flat = data.reshape(-1).exclude("next")
    for epoch in range(num_epochs):
        if epoch and recompute_advantage is not None:
            data = data.exclude("state_value", "advantage", "value_target")
            with torch.no_grad():
                recompute_advantage(data)
            flat = data.reshape(-1).exclude("next")
        for idx in torch.randperm(n_frames).split(mini_batch_size):
            out = loss_module(flat[idx])
            loss = total_loss(out)
            optimizer.zero_grad(set_to_none=True)
            if loss.requires_grad:
                loss.backward()
                # actor and critic groups clipped separately: the critic's large early errors
                # must not scale the policy's step down to nothing (or up, through the trunk)
                for group in optimizer.param_groups:
                    params = [p for p in group["params"] if p.requires_grad and p.grad is not None]
                    if params:
                        norm = float(torch.nn.utils.clip_grad_norm_(params, max_grad_norm, foreach=True))
                        key = f"grad_norm_{group['name']}"
                        sums[key] = sums.get(key, 0.0) + norm
                optimizer.step()
            for key in LOGGED_LOSS_KEYS:
                if key in out.keys():
                    sums[key] = sums.get(key, 0.0) + float(out[key].detach())
            count += 1
    return {key: value / max(count, 1) for key, value in sums.items()}

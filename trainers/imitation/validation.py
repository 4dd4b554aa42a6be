"""BC validation on held-out logged episodes: the loss terms and the open-loop metrics."""

from __future__ import annotations

from typing import Mapping

import torch
from tensordict import TensorDictBase

from policies import model_of
from trainers.evaluation.open_loop import OpenLoopMetrics
from trainers.objectives.bc import bc_loss

__all__ = ["validate_open_loop"]


@torch.no_grad()
def validate_open_loop(actor, val: TensorDictBase, batch_size: int, weights: Mapping[str, float]) -> dict[str, float]:
    """Validation loss and open-loop metrics on the held-out episodes (eval mode: no router noise)."""
    model = model_of(actor)
    was_training = model.training
    model.eval()
    metrics = OpenLoopMetrics()
    sums, n = {}, 0
    for start in range(0, val.batch_size[0], batch_size):
        batch = val[start : start + batch_size]
        out = actor[0](batch.clone())  # the model outputs; no action sampling needed
        _, parts = bc_loss(out, batch, weights)
        b = batch.batch_size[0]
        for k, v in parts.items():
            sums[k] = sums.get(k, 0.0) + float(v) * b
        n += b
        metrics.update(out, batch["action"], batch["future_ego"], batch["future_ego_mask"], batch["future_agents"],
                       batch["future_agents_mask"])
    model.train(was_training)
    return {**{k: v / max(n, 1) for k, v in sums.items()}, **metrics.compute()}

"""One BC optimisation step, shared by the trainer (trainers/bc.py) and `expertad-bench train`."""

from __future__ import annotations

from typing import Mapping

import torch
from tensordict import TensorDictBase

from trainers.objectives.bc import bc_loss

__all__ = ["bc_step"]


def bc_step(actor, model: torch.nn.Module, batch: TensorDictBase, weights: Mapping[str, float],
            optimizer: torch.optim.Optimizer, max_grad_norm: float,
            class_weights: torch.Tensor | None = None) -> tuple[TensorDictBase, dict]:
    """Forward the model on `batch` (actor[0]: every model output), the BC loss, backward, gradient
    clipping (`max_grad_norm` > 0), an optimiser step; returns the model outputs and the loss parts
    (with `grad_norm` when clipping). `class_weights`: the action CE's per-class weights, or None."""
    out = actor[0](batch.copy())  # model outputs (logits, waypoints, value, routing) on a shallow copy:
    # the model adds keys and never writes into its inputs, so the batch's tensors need no copy
    loss, parts = bc_loss(out, batch, weights, class_weights)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if max_grad_norm > 0:
        parts["grad_norm"] = torch.nn.utils.clip_grad_norm_(model.parameters(), float(max_grad_norm), foreach=True)
    optimizer.step()
    return out, parts

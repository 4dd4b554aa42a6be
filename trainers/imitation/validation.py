"""BC validation on held-out logged episodes: the loss terms and the open-loop metrics."""

from __future__ import annotations

from typing import Mapping

import torch
from tensordict import TensorDictBase

from expertad.heads import perception_targets
from policies import model_of
from trainers.evaluation.open_loop import OpenLoopMetrics
from trainers.objectives.bc import bc_loss, prediction_errors

__all__ = ["validate_open_loop"]


@torch.no_grad()
def validate_open_loop(actor, val: TensorDictBase, batch_size: int, weights: Mapping[str, float],
                       class_weights: torch.Tensor | None = None) -> dict[str, float]:
    """Validation loss (with the training's action class weights) and open-loop metrics on the
    held-out episodes (eval mode: no router noise).

    With a prediction head also ``pred_ade`` (mean error [m] over every valid agent and horizon) and
    ``pred_fde`` (at the last horizon, over the agents whose future exists there); with a perception
    head ``perc`` (L_perc, BCE) and ``perc_occ_mae`` (mean |σ(logit) - occupied share| per BEV token)."""
    model = model_of(actor)
    was_training = model.training
    model.eval()
    metrics = OpenLoopMetrics()
    sums, n = {}, 0
    pred = {"ade": 0.0, "ade_n": 0.0, "fde": 0.0, "fde_n": 0.0, "occ": 0.0, "occ_n": 0}
    for start in range(0, val.batch_size[0], batch_size):
        batch = val[start : start + batch_size]
        out = actor[0](batch.copy())  # the model outputs (shallow copy: see step.py); no action sampling needed
        _, parts = bc_loss(out, batch, weights, class_weights)
        b = batch.batch_size[0]
        for k, v in parts.items():
            sums[k] = sums.get(k, 0.0) + float(v) * b
        n += b
        if "pred_agents" in out.keys():
            dist, valid = prediction_errors(out["pred_agents"], batch["future_agents"], batch["future_agents_mask"])
            pred["ade"] += float((dist * valid).sum())
            pred["ade_n"] += float(valid.sum())
            pred["fde"] += float((dist[..., -1] * valid[..., -1]).sum())
            pred["fde_n"] += float(valid[..., -1].sum())
        if "perc_bev" in out.keys():
            occ = perception_targets(batch["bev"])[:, 0]  # [B, H/4, W/4]
            pred["occ"] += float((out["perc_bev"][:, 0].sigmoid() - occ).abs().sum())
            pred["occ_n"] += occ.numel()
        metrics.update(out, batch["action"], batch["future_ego"], batch["future_ego_mask"], batch["future_agents"],
                       batch["future_agents_mask"])
    model.train(was_training)
    res = {**{k: v / max(n, 1) for k, v in sums.items()}, **metrics.compute()}
    if pred["ade_n"]:
        res["pred_ade"] = pred["ade"] / pred["ade_n"]
    if pred["fde_n"]:
        res["pred_fde"] = pred["fde"] / pred["fde_n"]
    if pred["occ_n"]:
        res["perc_occ_mae"] = pred["occ"] / pred["occ_n"]
    return res

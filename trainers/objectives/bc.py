"""The behaviour-cloning objective and the training view it reads.

    L = alpha_1 L_perc + alpha_2 L_pred + [w_a CE(logits, action) + w_w L2(waypoints, future_ego | mask)]
        + alpha_4 L_switch + w_v MSE(V, RTG)

(paper eq. ``L_total``: L = α1·L_perc + α2·L_pred + α3·L_plan + α4·L_switch. L_plan is the bracket,
with α3 folded into w_a / w_w; L_pred = masked L2 of ``pred_agents`` on ``future_agents``
(loss.prediction_coeff = α2); L_perc = BCE of ``perc_bev`` on the current frame's occupancy /
drivable share per BEV token (loss.perception_coeff = α1, expertad.heads.perception_targets);
L_switch = N Σ_i f_i P_i, expertad.functional.switch_loss (loss.switch_coeff = α4). The value term
is an optional critic warm start for PPO.)

The action cross-entropy may weight the classes (`loss.action_weighting=balanced`): a demonstrator
changes lanes rarely (LANE_LEFT is 5.8 % of the decisions in the all-scenario teacher data, 2.4 %
on highway), and an unweighted CE fits those decisions worst. Class c gets w_c = (N / (C (n_c + 1)))^p
(n_c its count among the N logged training actions, C = 5 classes; p = `loss.action_weighting_power`,
1 = the "balanced" weights of King and Zeng 2001 / scikit-learn, the + 1 keeps an absent class
finite), and the CE is the w-weighted mean, CE_w = Σ_i w_{a_i} CE_i / Σ_i w_{a_i} (PyTorch's
`cross_entropy(weight=...)`). The weights come from the logged data and stay fixed through DAgger.
Measured on the all-scenario recipe: it doubles the share of lane changes copied and leaves the
closed-loop collision rate where it was (results/bc_action_weighting/), so it is off by default.
"""

from __future__ import annotations

from typing import Mapping

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase

from expertad.contract import OBS_KEYS
from expertad.functional import switch_loss
from expertad.heads import perception_targets

__all__ = ["TARGET_KEYS", "BC_KEYS", "LOSS_TERMS", "ACTION_WEIGHTINGS", "returns_to_go", "bc_view", "bc_loss",
           "loss_weights", "action_class_weights", "prediction_errors", "perception_loss"]

# every weight of the objective, read from the `loss` config as `<name>_coeff`
LOSS_TERMS = ("action", "waypoint", "switch", "value", "perception", "prediction")

TARGET_KEYS = ("action", "future_ego", "future_ego_mask", "future_agents", "future_agents_mask", "return_to_go",
               "episode")
BC_KEYS = tuple(OBS_KEYS) + TARGET_KEYS
ACTION_WEIGHTINGS = ("none", "balanced")  # loss.action_weighting


def loss_weights(loss_cfg) -> dict[str, float]:
    """{name: weight} for LOSS_TERMS from the `loss` config (`*_coeff` keys)."""
    return {name: float(loss_cfg[f"{name}_coeff"]) for name in LOSS_TERMS}


def action_class_weights(actions: torch.Tensor, num_actions: int, mode: str = "none",
                         power: float = 1.0) -> torch.Tensor | None:
    """Per-class weights [num_actions] of the action CE (module docstring), None for `mode="none"`.

    actions: the logged training actions [N] (class indices)."""
    if mode not in ACTION_WEIGHTINGS:
        raise ValueError(f"loss.action_weighting={mode!r}; expected one of {ACTION_WEIGHTINGS}")
    if mode == "none":
        return None
    if not power >= 0:
        raise ValueError(f"loss.action_weighting_power={power}; expected a number >= 0")
    actions = actions.reshape(-1).long()
    counts = torch.bincount(actions, minlength=num_actions).double()  # [C]
    weights = (actions.numel() / (num_actions * (counts + 1.0))).pow(float(power))
    return weights.float()


def prediction_errors(pred_agents: torch.Tensor, future_agents: torch.Tensor, mask: torch.Tensor):
    """Per (sample, agent, horizon) Euclidean error [m] of the motion prediction and its validity.

    pred_agents, future_agents [B, K, H, 2] (ego frame at t); mask [B, K, H] (the agent's logged future
    at that horizon exists). Returns (dist [B, K, H], valid float [B, K, H])."""
    dist = ((pred_agents - future_agents).pow(2).sum(-1) + 1e-6).sqrt()
    return dist, mask.to(dist.dtype)


def perception_loss(perc_bev: torch.Tensor, bev: torch.Tensor) -> torch.Tensor:
    """L_perc: mean BCE of the perception logits [B, 2, H/4, W/4] on the current frame's occupied /
    drivable share per BEV token (expertad.heads.perception_targets of the observation's BEV)."""
    return F.binary_cross_entropy_with_logits(perc_bev, perception_targets(bev).to(perc_bev.dtype))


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


def bc_loss(out: TensorDictBase, batch: TensorDictBase, weights: Mapping[str, float],
            class_weights: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """The BC loss of the module docstring; returns (total, parts) with parts detached for logging.

    `class_weights` [A] (action_class_weights) weight the action CE per logged class; the part `ce`
    is then the weighted CE the loss uses and `ce_unweighted` the plain one.

    The waypoint term is the mean Euclidean distance [m] over the (sample, horizon) pairs whose logged
    future exists (`future_ego_mask`); the prediction term the same over the (sample, agent, horizon)
    triples of `future_agents_mask`. The switch loss is used when the model writes routing outputs.
    """
    ce = F.cross_entropy(out["logits"], batch["action"], weight=class_weights)
    dist = ((out["waypoints"] - batch["future_ego"]).pow(2).sum(-1) + 1e-6).sqrt()  # [B, H]
    mask = batch["future_ego_mask"].to(dist.dtype)
    l2 = (dist * mask).sum() / mask.sum().clamp_min(1.0)
    total = weights["action"] * ce + weights["waypoint"] * l2
    parts = {"ce": ce.detach(), "l2": l2.detach()}
    if class_weights is not None:
        parts["ce_unweighted"] = F.cross_entropy(out["logits"].detach(), batch["action"])
    if "pred_agents" in out.keys():
        dist, valid = prediction_errors(out["pred_agents"], batch["future_agents"], batch["future_agents_mask"])
        pred = (dist * valid).sum() / valid.sum().clamp_min(1.0)  # L_pred [m]
        parts["pred"] = pred.detach()
        if weights.get("prediction", 0) > 0:
            total = total + weights["prediction"] * pred
    if "perc_bev" in out.keys():
        perc = perception_loss(out["perc_bev"], batch["bev"])  # L_perc
        parts["perc"] = perc.detach()
        if weights.get("perception", 0) > 0:
            total = total + weights["perception"] * perc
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

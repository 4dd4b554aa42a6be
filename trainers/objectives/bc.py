"""The behaviour-cloning objective and the training view it reads.

    L = w_a CE(logits, action) + w_w L2(waypoints, future_ego | mask) + alpha_4 L_switch + w_v MSE(V, RTG)

(paper Eq. L_total: the planning losses plus alpha_4 times the switch loss L_switch = N sum_i f_i P_i,
expertad.functional.switch_loss; the value term is an optional critic warm start for PPO.)
"""

from __future__ import annotations

from typing import Mapping

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase

from expertad.contract import OBS_KEYS
from expertad.functional import switch_loss

__all__ = ["TARGET_KEYS", "BC_KEYS", "returns_to_go", "bc_view", "bc_loss", "loss_weights"]

TARGET_KEYS = ("action", "future_ego", "future_ego_mask", "future_agents", "future_agents_mask", "return_to_go",
               "episode")
BC_KEYS = tuple(OBS_KEYS) + TARGET_KEYS


def loss_weights(loss_cfg) -> dict[str, float]:
    """{'action', 'waypoint', 'switch', 'value'} weights from the `loss` config (`*_coeff` keys)."""
    return {name: float(loss_cfg[f"{name}_coeff"]) for name in ("action", "waypoint", "switch", "value")}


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


def bc_loss(out: TensorDictBase, batch: TensorDictBase, weights: Mapping[str, float]) -> tuple[torch.Tensor, dict]:
    """The BC loss of the module docstring; returns (total, parts) with parts detached for logging.

    The waypoint term is the mean Euclidean distance [m] over the (sample, horizon) pairs whose logged
    future exists (`future_ego_mask`). The switch loss is used when the model writes routing outputs.
    """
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

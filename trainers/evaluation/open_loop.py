"""Open-loop metrics on held-out logged trajectories (docs/evaluation.md); pure tensor functions.

Shared by BC validation and `expertad-eval-env --dataset`. Horizons are policy steps t+1, t+2, t+3
(1 Hz, so 1 s, 2 s, 3 s). Positions are in the *current* ego frame (x forward, y left) [m].

- L2 at h: Euclidean distance between the planned waypoint and the logged future ego position at
  horizon h, averaged over samples whose future at h exists (episode not ended before t+h).
- planned-trajectory collision at h: the ego box (5 m x 2 m by default) placed at the planned
  waypoints overlaps a logged future agent box at *any* horizon up to h (cumulative, the
  UniAD/VAD convention), as a share of samples. The ego heading at a waypoint is the direction of
  travel from the previous waypoint (the origin for the first); agents are oriented boxes when
  their heading is given, else aligned with the current ego frame.
- action accuracy: argmax of the (masked) logits equals the logged action.
- routing: share of decisions sent to each expert (from `expert_mask`), mean routing entropy.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from expertad.contract import ACTION_NAMES
from expertad.functional import expert_load

__all__ = [
    "HORIZONS_S",
    "l2_errors",
    "waypoint_headings",
    "boxes_overlap",
    "planned_collisions",
    "action_correct",
    "OpenLoopMetrics",
]

HORIZONS_S = (1, 2, 3)
EGO_BOX = (5.0, 2.0)  # [m] length, width
AGENT_BOX = (5.0, 2.0)  # [m] length, width (highway-env's vehicle default)


def l2_errors(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor | None = None):
    """Per-sample, per-horizon L2 distance [m].

    pred, target: [B, H, 2]; valid: [B, H] bool (None = all valid). Returns (err [B, H], valid [B, H]),
    err zeroed where not valid.
    """
    if pred.shape != target.shape or pred.shape[-1] != 2:
        raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must both be [B, H, 2]")
    err = (pred - target).norm(dim=-1)
    if valid is None:
        valid = torch.ones(err.shape, dtype=torch.bool, device=err.device)
    valid = valid.to(torch.bool).reshape(err.shape)
    return torch.where(valid, err, torch.zeros_like(err)), valid


def waypoint_headings(waypoints: torch.Tensor, min_step: float = 0.1) -> torch.Tensor:
    """Heading [rad] of travel into each waypoint: [B, H, 2] -> [B, H]; 0 where it moved < min_step m."""
    prev = torch.cat([torch.zeros_like(waypoints[:, :1]), waypoints[:, :-1]], dim=1)
    delta = waypoints - prev
    heading = torch.atan2(delta[..., 1], delta[..., 0])
    return torch.where(delta.norm(dim=-1) < min_step, torch.zeros_like(heading), heading)


def boxes_overlap(
    c1: torch.Tensor, h1: torch.Tensor, size1: tuple[float, float],
    c2: torch.Tensor, h2: torch.Tensor, size2: tuple[float, float],
) -> torch.Tensor:
    """Oriented-rectangle overlap by the separating-axis theorem; broadcasts over leading dims.

    c: [..., 2] centres [m], h: [...] headings [rad], size: (length, width) [m]. Returns bool [...].
    """
    half1 = (size1[0] / 2, size1[1] / 2)
    half2 = (size2[0] / 2, size2[1] / 2)
    u1 = torch.stack([h1.cos(), h1.sin()], -1)
    v1 = torch.stack([-h1.sin(), h1.cos()], -1)
    u2 = torch.stack([h2.cos(), h2.sin()], -1)
    v2 = torch.stack([-h2.sin(), h2.cos()], -1)
    d = c2 - c1
    separated = torch.zeros(torch.broadcast_shapes(d.shape[:-1], u1.shape[:-1], u2.shape[:-1]), dtype=torch.bool,
                            device=d.device)
    for axis in (u1, v1, u2, v2):
        dist = (d * axis).sum(-1).abs()
        r1 = half1[0] * (u1 * axis).sum(-1).abs() + half1[1] * (v1 * axis).sum(-1).abs()
        r2 = half2[0] * (u2 * axis).sum(-1).abs() + half2[1] * (v2 * axis).sum(-1).abs()
        separated = separated | (dist > r1 + r2)
    return ~separated


def planned_collisions(
    waypoints: torch.Tensor,
    agents_xy: torch.Tensor,
    agents_valid: torch.Tensor,
    agents_heading: torch.Tensor | None = None,
    ego_box: tuple[float, float] = EGO_BOX,
    agent_box: tuple[float, float] = AGENT_BOX,
) -> torch.Tensor:
    """Cumulative planned-trajectory collision per horizon.

    waypoints [B, H, 2]; agents_xy [B, K, H, 2]; agents_valid [B, K, H] bool; agents_heading
    [B, K, H] or None (aligned with the ego frame). Returns bool [B, H]: True at h when the ego box at
    some waypoint <= h overlaps a valid agent box at the same horizon.
    """
    if agents_xy.dim() != 4 or agents_xy.shape[-1] != 2 or waypoints.shape[1] != agents_xy.shape[2]:
        raise ValueError(f"agents_xy {tuple(agents_xy.shape)} must be [B, K, H, 2] matching waypoints "
                         f"{tuple(waypoints.shape)}")
    ego_h = waypoint_headings(waypoints)  # [B, H]
    if agents_heading is None:
        agents_heading = torch.zeros(agents_xy.shape[:-1], dtype=agents_xy.dtype, device=agents_xy.device)
    hit = boxes_overlap(
        waypoints[:, None], ego_h[:, None], ego_box, agents_xy, agents_heading, agent_box
    ) & agents_valid.to(torch.bool)  # [B, K, H]
    per_h = hit.any(dim=1)  # [B, H]
    return per_h.cummax(dim=1).values


def action_correct(logits: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """bool [B]: argmax(logits) == action (categorical index)."""
    return logits.argmax(-1) == action.reshape(logits.shape[:-1]).long()


class OpenLoopMetrics:
    """Accumulates the open-loop metrics over batches; `compute()` -> flat dict of floats.

    Keys: l2_1s, l2_2s, l2_3s, l2_mean, collision_1s.., action_accuracy, action_recall_<action> (share
    of the logged decisions of that meta-action the argmax gets right, for every action logged at
    least once: ACTION_NAMES, lower case), and with routing outputs
    expert_load_<i> (expertad.functional.expert_load: each expert's share of all routing
    assignments, summing to 1), routing_entropy, dead_experts.
    """

    def __init__(self, horizons: tuple[int, ...] = HORIZONS_S):
        self.horizons = horizons
        self.l2_sum = torch.zeros(len(horizons), dtype=torch.float64)
        self.l2_count = torch.zeros(len(horizons), dtype=torch.float64)
        self.coll_sum = torch.zeros(len(horizons), dtype=torch.float64)
        self.coll_count = 0
        self.correct = 0
        self.count = 0
        self.class_correct: torch.Tensor | None = None  # [A] right argmax per logged action
        self.class_count: torch.Tensor | None = None  # [A] logged decisions per action
        self.load_sum: torch.Tensor | None = None
        self.entropy_sum = 0.0

    @torch.no_grad()
    def update(
        self,
        out: Mapping[str, torch.Tensor],
        action: torch.Tensor,
        future_ego: torch.Tensor | None = None,
        future_ego_valid: torch.Tensor | None = None,
        agents_xy: torch.Tensor | None = None,
        agents_valid: torch.Tensor | None = None,
        agents_heading: torch.Tensor | None = None,
    ) -> None:
        """out: model outputs (logits [B,5], waypoints [B,H,2], routing keys optional)."""
        logits = out["logits"]
        b = logits.shape[0]
        right = action_correct(logits, action)
        self.correct += int(right.sum())
        self.count += b
        logged = action.reshape(-1).long()
        n_act = logits.shape[-1]
        count = torch.bincount(logged, minlength=n_act)
        correct = torch.bincount(logged[right.reshape(-1)], minlength=n_act)
        self.class_count = count if self.class_count is None else self.class_count + count
        self.class_correct = correct if self.class_correct is None else self.class_correct + correct
        if future_ego is not None:
            err, valid = l2_errors(out["waypoints"].double(), future_ego.double(), future_ego_valid)
            self.l2_sum += err.sum(0)
            self.l2_count += valid.sum(0)
        if agents_xy is not None:
            coll = planned_collisions(out["waypoints"].float(), agents_xy.float(), agents_valid,
                                      None if agents_heading is None else agents_heading.float())
            self.coll_sum += coll.sum(0).double()
            self.coll_count += b
        if "expert_mask" in out.keys():
            load = out["expert_mask"].float().sum(0).double()
            self.load_sum = load if self.load_sum is None else self.load_sum + load
            self.entropy_sum += float(out["routing_entropy"].double().sum())

    def compute(self) -> dict[str, float]:
        res: dict[str, float] = {}
        if self.count:
            res["action_accuracy"] = self.correct / self.count
            for a, (right, n) in enumerate(zip(self.class_correct.tolist(), self.class_count.tolist())):
                if n:
                    name = ACTION_NAMES[a].lower() if a < len(ACTION_NAMES) else str(a)
                    res[f"action_recall_{name}"] = right / n
        if self.l2_count.sum() > 0:
            l2 = self.l2_sum / self.l2_count.clamp_min(1)
            for i, h in enumerate(self.horizons):
                res[f"l2_{h}s"] = float(l2[i])
            res["l2_mean"] = float(l2.mean())
        if self.coll_count:
            coll = self.coll_sum / self.coll_count
            for i, h in enumerate(self.horizons):
                res[f"collision_{h}s"] = float(coll[i])
        if self.load_sum is not None and self.count:
            load = expert_load(self.load_sum[None])  # the counts of all batches: shares summing to 1
            for i, v in enumerate(load.tolist()):
                res[f"expert_load_{i}"] = v
            res["dead_experts"] = float((load == 0).sum())
            res["routing_entropy"] = self.entropy_sum / self.count
        return res

"""Output heads of Expert-ADS / DenseADS: the pooled features, planner (logits + waypoints), value,
motion prediction (paper L_pred) and perception (paper L_perc) heads."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import ModelConfig

__all__ = ["HeadPool", "PlannerHead", "ValueHead", "PredictionHead", "PerceptionHead", "perception_targets"]


# --------------------------------------------------------------------------------------------
class HeadPool(nn.Module):
    """Features of the planner and value heads: [B, L, d] (+ current ego status and command)
    -> [B, 2d (+d)], mean and max over the query tokens (computed once, shared by both heads)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.norm = nn.LayerNorm(d)
        self.ego_status = (nn.Linear(cfg.ego_features + cfg.num_commands, d)
                           if cfg.planner_ego_status else None)
        self.out_features = 3 * d if cfg.planner_ego_status else 2 * d
        scale = torch.ones(cfg.ego_features)
        scale[0], scale[4] = 1 / 20, 1 / 5  # speed [m/s], acceleration [m/s^2] to O(1)
        self.register_buffer("ego_scale", scale, persistent=False)

    def forward(self, feats: torch.Tensor, ego: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
        h = self.norm(feats)
        parts = [h.mean(1), h.amax(1)]
        if self.ego_status is not None:
            parts.append(self.ego_status(torch.cat([ego[:, -1] * self.ego_scale, command], -1)))
        return torch.cat(parts, -1)


class PlannerHead(nn.Module):
    """Planning module: logits over the 5 meta-actions (unavailable ones set to ``masked_logit``)
    and ego waypoints [B, n_wp, 2] in metres at 1/2/3 s, from the pooled features."""

    def __init__(self, cfg: ModelConfig, in_features: int):
        super().__init__()
        hid = cfg.planner_hidden
        self.trunk = nn.Sequential(nn.Linear(in_features, hid), nn.GELU(), nn.Linear(hid, hid), nn.GELU())
        self.logits = nn.Linear(hid, cfg.num_actions)
        self.waypoints = nn.Linear(hid, 2 * cfg.num_waypoints)
        self.scale, self.masked_logit, self.n_wp = cfg.waypoint_scale, cfg.masked_logit, cfg.num_waypoints

    def forward(self, pooled: torch.Tensor, action_mask: torch.Tensor):
        h = self.trunk(pooled)
        logits = self.logits(h).masked_fill(~action_mask, self.masked_logit)  # [B, 5]
        waypoints = self.waypoints(h).view(-1, self.n_wp, 2) * self.scale  # [B, 3, 2]
        return logits, waypoints


class ValueHead(nn.Module):
    """State value V(s) [B, 1] for PPO, in return units, from the same pooled features as the planner.

    PopArt (van Hasselt et al. 2016, "Learning values across many orders of magnitude"): the MLP
    predicts a *normalised* value and the head returns ``sigma * net(pooled) + mu``, where ``mu``
    and ``sigma`` are running statistics of the value targets (buffers, saved with the model).
    ``update_target_stats`` moves them and rescales the last layer so that every output is
    preserved ("ART"), and a critic loss divided by ``sigma**2`` is the L2 loss in normalised units
    (trainers/objectives/ppo.py). Returns of the eight scenarios range from about 1 (exit) to
    about 23 (highway): without this the value head, trained with Adam at a small learning rate,
    takes tens of thousands of steps just to reach the scale of the targets. With the initial
    statistics (mu = 0, sigma = 1) the head is a plain MLP.
    """

    min_std = 1e-2  # [return units] floor of sigma, so constant targets cannot blow the weights up

    def __init__(self, cfg: ModelConfig, in_features: int):
        super().__init__()
        hid = cfg.planner_hidden
        self.net = nn.Sequential(nn.Linear(in_features, hid), nn.GELU(), nn.Linear(hid, 1))
        self.register_buffer("target_mean", torch.zeros(()))  # mu
        self.register_buffer("target_sq_mean", torch.ones(()))  # nu = E[target^2]; sigma^2 = nu - mu^2
        self.register_buffer("target_updates", torch.zeros((), dtype=torch.long))

    def target_std(self) -> torch.Tensor:
        """sigma [] of the value targets (>= min_std)."""
        return (self.target_sq_mean - self.target_mean ** 2).clamp_min(self.min_std ** 2).sqrt()

    def forward(self, pooled: torch.Tensor) -> torch.Tensor:
        return self.net(pooled) * self.target_std() + self.target_mean

    @torch.no_grad()
    def update_target_stats(self, targets: torch.Tensor, beta: float) -> None:
        """Move (mu, nu) toward the batch's targets with step max(1 / n, beta) (n = updates so far,
        so the first batches average exactly) and keep every output unchanged:
        W' = W sigma / sigma', b' = (sigma b + mu - mu') / sigma' (PopArt, Algorithm 1)."""
        if not 0.0 < beta <= 1.0:
            raise ValueError(f"beta={beta}: expected a number in (0, 1]")
        targets = targets.detach().reshape(-1).to(self.target_mean.dtype)
        if targets.numel() == 0:
            return
        old_mean, old_std = self.target_mean.clone(), self.target_std()
        step = max(1.0 / float(self.target_updates + 1), beta)
        self.target_mean.lerp_(targets.mean(), step)
        self.target_sq_mean.lerp_(targets.pow(2).mean(), step)
        self.target_updates += 1
        new_std = self.target_std()
        last = self.net[-1]
        last.weight.mul_(old_std / new_std)
        last.bias.copy_((old_std * last.bias + old_mean - self.target_mean) / new_std)


class PredictionHead(nn.Module):
    """Motion prediction (the paper's L_pred): per agent query token of the fused features, the
    agent's future positions at the waypoint horizons, ``pred_agents`` [B, K, H, 2] in the current
    ego frame [m], as the agent's current position plus a predicted displacement. Per token, so
    permuting the agent slots permutes the predictions."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.k, self.n_wp, self.scale = cfg.num_agents, cfg.num_waypoints, cfg.waypoint_scale
        self.net = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, cfg.planner_hidden), nn.GELU(),
                                 nn.Linear(cfg.planner_hidden, 2 * cfg.num_waypoints))

    def forward(self, feats: torch.Tensor, agents: torch.Tensor) -> torch.Tensor:
        # feats [B, L, d] (agent queries first), agents [B, K, T, F] raw observation
        disp = self.net(feats[:, : self.k]).view(-1, self.k, self.n_wp, 2) * self.scale  # [B, K, H, 2]
        return agents[:, :, -1, None, 1:3] + disp


class PerceptionHead(nn.Module):
    """Perception auxiliary (the paper's L_perc), fitted to this observation: from each task's
    aligned BEV features (tracking -> vehicles, mapping -> road), the logits of the share of
    occupied (BEV channel 0) and of drivable (channel 3) cells at the current frame in each BEV
    token's 4x4-cell patch, ``perc_bev`` [B, 2, H/4, W/4]. It supervises what the Perception
    Adapter's λ_tracking / λ_mapping keep."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.hw = (cfg.bev_height // 4, cfg.bev_width // 4)
        self.occupancy, self.drivable = nn.Linear(d, 1), nn.Linear(d, 1)

    def forward(self, bev_track: torch.Tensor, bev_map: torch.Tensor) -> torch.Tensor:
        # bev_* [B, N, d], N = H/4·W/4 row-major -> [B, 2, H/4, W/4]
        out = torch.cat([self.occupancy(bev_track), self.drivable(bev_map)], -1)  # [B, N, 2]
        return out.transpose(1, 2).reshape(out.shape[0], 2, *self.hw)


def perception_targets(bev: torch.Tensor) -> torch.Tensor:
    """Targets of :class:`PerceptionHead` from the observation's BEV [B, T, C, H, W]: share of occupied
    / drivable cells of the current frame per 4x4 patch, [B, 2, H/4, W/4] in [0, 1]."""
    cur = bev[:, -1][:, [0, 3]].float()  # [B, 2, H, W]
    return F.avg_pool2d(cur, 4)

"""Expert-ADS (Perception Adapter + Mixture of Sparse Experts) and the DenseADS baseline.

Both read the observation TensorDict of docs/CONTRACTS.md and write ``logits`` [B,5],
``waypoints`` [B,3,2], ``state_value`` [B,1], ``pred_agents`` [B,K,3,2] (motion prediction) and
``perc_bev`` [B,2,H/4,W/4] (perception auxiliary logits); Expert-ADS also writes ``router_logits``,
``router_probs``, ``expert_mask``, ``expert_weights`` [B,8] and ``routing_entropy`` [B].
Any leading batch shape is accepted (flattened internally, restored on output).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn as nn

from .config import EXPERT_NAMES, ModelConfig
from .contract import DENSE_OUT_KEYS, EXPERT_OUT_KEYS, OBS_KEYS, ROUTING_KEYS
from .heads import HeadPool, PerceptionHead, PlannerHead, PredictionHead, ValueHead
from .modules import (BEVEncoder, CrossAttention, MixtureOfSparseExperts, PerceptionAdapter, ModalityTokenizer,
                      QueryTransformer, modality_token_features, _ffn)

__all__ = ["ExpertADS", "DenseADS", "build_model", "num_params", "OBS_KEYS", "ROUTING_KEYS"]



class _Base(nn.Module):
    """Shared trunk: BEV encoder, tracking / mapping transformers, ego query, heads."""

    in_keys = list(OBS_KEYS)

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.bev_encoder = BEVEncoder(cfg)
        self.tracking = QueryTransformer(cfg.history * cfg.agent_features, cfg)  # agent query [B, K, d]
        self.mapping = QueryTransformer(cfg.lane_points * cfg.lane_features, cfg)  # map query [B, M, d]
        self.ego_embed = nn.Parameter(torch.randn(cfg.num_ego_embed, d) * 0.02)  # learnable embedding
        self.head_pool = HeadPool(cfg)
        self.planner = PlannerHead(cfg, self.head_pool.out_features)
        self.value = ValueHead(cfg, self.head_pool.out_features)
        self.tokenizer = ModalityTokenizer(cfg)
        # False: the value head reads the shared features through a stop-gradient, so a value loss
        # trains the value head only and leaves the trunk (and so the policy) alone (set_value_trunk_grad)
        self.value_trunk_grad = True

    # ------------------------------------------------------------------ input handling
    def _read(self, td) -> tuple[dict[str, torch.Tensor], torch.Size]:
        cfg = self.cfg
        expected = cfg.obs_shapes()
        bev = td.get("bev", None)
        if bev is None:
            raise KeyError("observation has no 'bev' entry")
        batch_shape = bev.shape[: bev.dim() - 4]
        obs = {}
        dtype = next(self.parameters()).dtype
        for key, shape in expected.items():
            value = td.get(key, None)
            if value is None:
                raise KeyError(f"observation is missing {key!r} (expected shape [*batch, {', '.join(map(str, shape))}])")
            if tuple(value.shape) != tuple(batch_shape) + shape:
                raise ValueError(f"observation {key!r} has shape {tuple(value.shape)}; expected "
                                 f"{tuple(batch_shape) + shape} (batch {tuple(batch_shape)})")
            value = value.reshape((-1,) + shape)
            name = key[1] if isinstance(key, tuple) else key
            obs[name] = value.bool() if name == "action_mask" else value.to(dtype)
        return obs, batch_shape

    def _write(self, td, batch_shape, outputs: dict[str, torch.Tensor]):
        for key, value in outputs.items():
            td.set(key, value.reshape(tuple(batch_shape) + tuple(value.shape[1:])))
        return td

    def _queries(self, obs, bev_track, bev_map) -> torch.Tensor:
        b = obs["agents"].shape[0]
        tok = self.tokenizer
        agents = (obs["agents"] * tok.a_scale).flatten(2)  # [B, K, T·F], metres and m/s to O(1)
        lanes = (obs["map"] * tok.l_scale).flatten(2)  # [B, M, P·F]
        agent_q = self.tracking(agents, bev_track)  # [B, K, d]
        map_q = self.mapping(lanes, bev_map)  # [B, M, d]
        return torch.cat([agent_q, map_q, self.ego_embed.expand(b, -1, -1)], 1)  # F_ego [B, L, d]

    def _build_aux_heads(self) -> None:
        # the auxiliary heads are built last, so the other modules draw the same initial weights
        # from the global RNG as before the heads existed (same seeds -> same routing at init)
        self.prediction = PredictionHead(self.cfg)  # pred_agents (L_pred)
        self.perception = PerceptionHead(self.cfg)  # perc_bev (L_perc)

    def _heads(self, feats, obs, bev_track, bev_map) -> dict[str, torch.Tensor]:
        pooled = self.head_pool(feats, obs["ego"], obs["command"])  # [B, 3d]
        logits, waypoints = self.planner(pooled, obs["action_mask"])
        value = self.value(pooled if self.value_trunk_grad else pooled.detach())
        return {"logits": logits, "waypoints": waypoints, "state_value": value,
                "pred_agents": self.prediction(feats, obs["agents"]),  # [B, K, H, 2]
                "perc_bev": self.perception(bev_track, bev_map)}  # [B, 2, H/4, W/4]

    def set_router_noise(self, enabled: bool) -> "_Base":
        """Switch router noise on/off (off for PPO: deterministic routing). No-op for DenseADS."""
        return self

    def set_value_trunk_grad(self, enabled: bool) -> "_Base":
        """Whether value-loss gradients reach the shared trunk (True) or only the value head (False:
        PPO fine-tuning of a BC policy, whose features the critic's early, large errors would rewrite)."""
        self.value_trunk_grad = bool(enabled)
        return self

    def update_value_normalizer(self, targets: torch.Tensor, beta: float) -> None:
        """PopArt step of the value head's target statistics (ValueHead.update_target_stats)."""
        self.value.update_target_stats(targets, beta)

    def value_target_std(self) -> torch.Tensor:
        """sigma of the value targets: a critic loss divided by sigma**2 is in normalised units."""
        return self.value.target_std()

    def forward(self, td):
        obs, batch_shape = self._read(td)
        return self._write(td, batch_shape, self.forward_tensors(obs))

    def forward_tensors(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        raise NotImplementedError


class ExpertADS(_Base):
    """Expert-ADS: BEV encoder -> Perception Adapter -> tracking / mapping transformers -> ego query
    -> Mixture of Sparse Experts (router + 8 sparse experts) -> planner / value heads."""

    out_keys = list(EXPERT_OUT_KEYS)

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.adapter = PerceptionAdapter(cfg) if cfg.use_pa else None
        self.mose = MixtureOfSparseExperts(cfg)
        self._build_aux_heads()

    def set_router_noise(self, enabled: bool) -> "ExpertADS":
        self.mose.noise_enabled = bool(enabled)
        return self

    def forward_tensors(self, obs):
        bev = self.bev_encoder(obs["bev"])  # [B, N, d]
        bev_track, bev_map = self.adapter(bev) if self.adapter is not None else (bev, bev)
        f_ego = self._queries(obs, bev_track, bev_map)  # [B, L, d]
        f_motion, gate = self.mose(f_ego, self.tokenizer.lazy(obs, bev))  # [B, L, d]
        out = self._heads(f_ego + f_motion, obs, bev_track, bev_map)
        out.update(router_logits=gate.logits, router_probs=gate.probs, expert_mask=gate.mask,
                   expert_weights=gate.weights, routing_entropy=gate.stats["entropy"])
        return out


class DenseADS(_Base):
    """DenseADS baseline: same encoder, tracking / mapping transformers and planner head, no
    Perception Adapter, and one dense attention prediction block in which the ego query attends to
    the concatenation of all eight modality token sets (each embedded by FC + LayerNorm)."""

    out_keys = list(DENSE_OUT_KEYS)

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        d = cfg.d_model
        feats = modality_token_features(cfg)
        self.embeds = nn.ModuleDict({n: nn.Sequential(nn.Linear(feats[n], d), nn.LayerNorm(d)) for n in EXPERT_NAMES})
        self.query_norm = nn.LayerNorm(d)
        self.attn = CrossAttention(d, cfg.heads, "dense")
        self.ffn_norm = nn.LayerNorm(d)
        self.ffn = _ffn(d, cfg.ffn_mult)
        self._build_aux_heads()

    def forward_tensors(self, obs):
        bev = self.bev_encoder(obs["bev"])
        f_ego = self._queries(obs, bev, bev)
        tokens = self.tokenizer(obs, bev)
        context = torch.cat([self.embeds[n](tokens[n]) for n in EXPERT_NAMES], 1)  # [B, ΣLm, d]
        h = f_ego + self.attn(self.query_norm(f_ego), context)
        h = h + self.ffn(self.ffn_norm(h))
        return self._heads(h, obs, bev, bev)


def build_model(cfg: ModelConfig | dict[str, Any], **overrides: Any) -> ExpertADS | DenseADS:
    """Build ``ExpertADS`` (kind="expert") or ``DenseADS`` (kind="dense") from a config or dict."""
    cfg = ModelConfig.from_dict(cfg if isinstance(cfg, dict) else cfg.to_dict())
    if overrides:
        cfg = cfg.replace(**overrides)
    return ExpertADS(cfg) if cfg.kind == "expert" else DenseADS(cfg)


def num_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


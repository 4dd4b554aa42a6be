"""Building blocks of Expert-ADS / DenseADS: BEV encoder, Perception Adapter, query transformers,
sparse experts and the Mixture of Sparse Experts (MoSE); the output heads are in heads.py."""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import EXPERT_NAMES, ModelConfig
from .attention import softmax_rows as _softmax_rows
from .attention import sparse_attention, token_pair_attention
from .functional import GateOutput, noisy_top_k_gate, routing_stats, soft_top_k

__all__ = [
    "BEVEncoder", "PerceptionAdapter", "QueryTransformer", "CrossAttention", "SparseExpert",
    "MixtureOfSparseExperts", "ModalityTokenizer", "modality_token_features",
]


def _ffn(d: int, mult: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d, mult * d), nn.GELU(), nn.Linear(mult * d, d))


# --------------------------------------------------------------------------------------------
class BEVEncoder(nn.Module):
    """Small CNN over the BEV raster history: [B, T, C, H, W] -> BEV tokens [B, H/4·W/4, d].

    Every frame is patch-embedded by the same 4x4 / stride-4 convolution; the per-frame features
    are normalised and pooled over time (the paper's frame-agnostic BEV~), mixed by a 3x3
    convolution, projected to d and given a learned position embedding (row-major cells, row 0 =
    rear, col 0 = left)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        h = cfg.bev_hidden
        self.patch = nn.Conv2d(cfg.bev_channels, h, 4, stride=4)
        self.norm = nn.GroupNorm(1, h)  # per-frame normalisation over (channels, cells)
        self.mix = nn.Conv2d(h, 2 * h, 3, padding=1)
        self.proj = nn.Linear(2 * h, cfg.d_model)
        self.num_tokens = (cfg.bev_height // 4) * (cfg.bev_width // 4)
        self.pos = nn.Parameter(torch.randn(self.num_tokens, cfg.d_model) * 0.02)

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        b, t = bev.shape[:2]
        x = F.gelu(self.norm(self.patch(bev.flatten(0, 1))))  # [B·T, h, H/4, W/4]
        x = x.view(b, t, *x.shape[1:]).mean(1)  # [B, h, H/4, W/4]  pool over time
        x = F.gelu(self.mix(x))  # [B, 2h, H/4, W/4]
        return self.proj(x.flatten(2).transpose(1, 2)) + self.pos  # [B, N, d]


# --------------------------------------------------------------------------------------------
class PerceptionAdapter(nn.Module):
    """Learned Adapter + Alignment Layer for each perception task (paper eqs. q1, lambda_, bev:output).

        s_t = (1/HW) Σ_ij BEV~_:,ij ⊙ w_t           (q1)         [B, d]
        λ_t = soft_top_k(s_t, τ, ε)                  (lambda_)    [B, d] in [0,1], Σ = τ
        F_align,t = MLP_t(BEV ⊙ λ_t) + BEV           (bev:output) [B, N, d]

    ``pa_mlp=False`` drops the MLP (F = BEV⊙λ + BEV), ``pa_residual=False`` drops the residual
    (F = MLP(BEV⊙λ)), the paper's PA ablation."""

    tasks = ("tracking", "mapping")

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.tau, self.epsilon, self.iters = cfg.tau, cfg.pa_epsilon, cfg.pa_iters
        self.regularizer = cfg.pa_regularizer  # Shannon (Lei et al., default) or binary entropy
        self.use_mlp, self.use_residual = cfg.pa_mlp, cfg.pa_residual
        self.task_weights = nn.Parameter(1.0 + 0.5 * torch.randn(len(self.tasks), d))  # w_t  [2, d]
        self.mlps = nn.ModuleList(
            nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, d)) if cfg.pa_mlp else nn.Identity()
            for _ in self.tasks)

    def selection(self, bev: torch.Tensor) -> torch.Tensor:
        """λ for every task: [B, 2, d]."""
        pooled = F.layer_norm(bev, bev.shape[-1:]).mean(1)  # [B, d]  mean_ij BEV~
        scores = pooled[:, None, :] * self.task_weights  # [B, 2, d]  (q1)
        return soft_top_k(scores, self.tau, self.epsilon, self.iters,
                          regularizer=self.regularizer)  # (lambda_), both tasks in one solve

    def forward(self, bev: torch.Tensor) -> tuple[torch.Tensor, ...]:
        lam = self.selection(bev)  # [B, 2, d]
        out = []
        for t, mlp in enumerate(self.mlps):
            selected = bev * lam[:, t, None, :]  # BEV ⊙ λ_t  [B, N, d]
            aligned = mlp(selected)
            out.append(aligned + bev if self.use_residual else aligned)
        return tuple(out)


# --------------------------------------------------------------------------------------------
class CrossAttention(nn.Module):
    """Multi-head cross attention with the sparse patterns of :func:`sparse_attention`."""

    def __init__(self, d: int, heads: int, pattern: str = "dense", *, block_size=None, window=None, topk=None,
                 key_sets=None):
        super().__init__()
        self.heads, self.pattern = heads, pattern
        # key_sets: C_i per query position, by meaning (ModelConfig.expert_key_sets); None = index arithmetic
        self.kw = {"block_size": block_size, "window": window, "topk": topk, "key_sets": key_sets}
        self.q_proj = nn.Linear(d, d)
        self.kv_proj = nn.Linear(d, 2 * d)
        self.o_proj = nn.Linear(d, d)

    def forward(self, query: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        b, lq, d = query.shape
        lk = context.shape[1]
        h = self.heads
        if self.pattern == "dense" and 2 * h * lq <= lk:
            return self._dense_absorbed(query, context)
        q = self.q_proj(query).view(b, lq, h, d // h).transpose(1, 2)  # [b, h, Lq, dh]
        # one contiguous copy for k and v: the blocked / banded gathers are slow on strided views
        k, v = self.kv_proj(context).view(b, lk, 2, h, d // h).permute(2, 0, 3, 1, 4).contiguous()  # [b, h, Lk, dh]
        out = sparse_attention(q, k, v, self.pattern, **self.kw)  # [b, h, Lq, dh]
        return self.o_proj(out.transpose(1, 2).reshape(b, lq, d))

    def pairs(self, query: torch.Tensor, context: torch.Tensor, rows: torch.Tensor,
              positions: torch.Tensor) -> torch.Tensor:
        """Per-token dispatch: query [P, d] (one F_ego token per pair, at ``positions`` [P]),
        context [B', Lk, d], rows [P] the context row of each pair -> [P, d]."""
        p_count, d = query.shape
        b, lk = context.shape[:2]
        h = self.heads
        q = self.q_proj(query).view(p_count, h, d // h)  # [P, h, dh]
        k, v = self.kv_proj(context).view(b, lk, 2, h, d // h).permute(2, 0, 3, 1, 4).contiguous()  # [b, h, Lk, dh]
        out = token_pair_attention(q, k, v, rows, positions, self.pattern, topk=self.kw["topk"],
                                   key_sets=self.kw["key_sets"])  # [P, h, dh]
        return self.o_proj(out.reshape(p_count, d))

    def _dense_absorbed(self, query: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        # Dense attention with few queries over many keys (heads·Lq <= Lk/2, e.g. the tracking /
        # mapping transformers' 8 / 6 queries over 64 BEV tokens), the same function evaluated without
        # ever building K and V: per head, Q_h K_hᵀ = (Q_h W_k,h) Cᵀ + Q_h b_k,h, and the last
        # term is constant along the keys so it cancels in the softmax; P_h V_h = (P_h C) W_v,hᵀ +
        # b_v,h since the rows of P_h sum to 1. Skips the [B, Lk, 2d] key/value projection and its
        # head-major copy (fewer FLOPs when heads·Lq < Lk).
        b, lq, d = query.shape
        h = self.heads
        dh = d // h
        w_k, w_v = self.kv_proj.weight[:d].view(h, dh, d), self.kv_proj.weight[d:].view(h, dh, d)
        b_v = self.kv_proj.bias[d:].view(h, 1, dh)
        q = self.q_proj(query).view(b, lq, h, dh).transpose(1, 2) * (1.0 / math.sqrt(dh))  # [b, h, Lq, dh]
        q_c = torch.matmul(q, w_k).reshape(b, h * lq, d)  # [b, h·Lq, d]  queries in context space
        p = _softmax_rows(torch.bmm(q_c, context.transpose(1, 2)))  # [b, h·Lq, Lk]
        pc = torch.bmm(p, context).view(b, h, lq, d)  # [b, h, Lq, d]
        out = torch.matmul(pc, w_v.transpose(1, 2)) + b_v  # [b, h, Lq, dh]
        return self.o_proj(out.transpose(1, 2).reshape(b, lq, d))


class QueryTransformer(nn.Module):
    """Tracking / mapping transformer: object tokens (agents with their history, or lane
    polylines, flattened and embedded) cross-attend to their task's aligned BEV, then an FFN.
    [B, n, in_features] x [B, N, d] -> queries [B, n, d]."""

    def __init__(self, in_features: int, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.embed = nn.Sequential(nn.Linear(in_features, d), nn.LayerNorm(d))
        self.norm_q = nn.LayerNorm(d)
        self.attn = CrossAttention(d, cfg.heads)
        self.norm_f = nn.LayerNorm(d)
        self.ffn = _ffn(d, cfg.ffn_mult)

    def forward(self, objects: torch.Tensor, bev: torch.Tensor) -> torch.Tensor:
        x = self.embed(objects)
        x = x + self.attn(self.norm_q(x), bev)
        return x + self.ffn(self.norm_f(x))


# --------------------------------------------------------------------------------------------
# Modality tokens of the eight experts (no learnt weights: fixed rearrangements of the observation)
# --------------------------------------------------------------------------------------------
def modality_token_features(cfg: ModelConfig) -> dict[str, int]:
    """Feature width of every expert's raw modality tokens."""
    return {"tracking": cfg.agent_features + 1, "mapping": cfg.lane_features + 1, "velocity": 6, "yaw": 6,
            "acceleration": 6, "reference_point": 6, "bev": cfg.d_model, "command": cfg.d_model + cfg.num_commands}


class ModalityTokenizer(nn.Module):
    """Raw token sequences of each expert's modality, [B, L_m, F_m] (lengths with the defaults):

    tracking        K·T = 32 agent states [present, x/50, y/50, vx/20, vy/20, cos h, sin h, t]
    mapping         M·P = 72 lane points  [valid, x/50, y/50, cos h, sin h, p]
    velocity        T + K·T = 36 time steps, the ego track then each agent's track:
                    [is_ego, present, speed/20 | vx/20, 0 | vy/20, accel/5 | 0, t]
    yaw             same layout: [is_ego, present, cos h, sin h, yaw rate | 0, t]
    acceleration    same layout: [is_ego, present, accel/5 | Δvx/5, speed/20 | Δvy/5, lateral offset | 0, t]
                    (Δv = change of the agent's velocity over one policy step)
    reference_point R + M·P = 77: route points then lane points [is_ref, valid, x/50, y/50, cos h, sin h]
    bev             H/4·W/4 = 64 BEV encoder tokens (before the Perception Adapter)
    command         the BEV tokens with the command one-hot appended (command-conditioned scene)

    Linear rearrangements are fixed matrices (buffers, not saved in checkpoints), so a modality
    costs a few ops; :meth:`lazy` builds a modality only when its expert runs."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        t, fa, fl, fe, fr = cfg.history, cfg.agent_features, cfg.lane_features, cfg.ego_features, cfg.ref_point_features
        tfeat = torch.linspace(0.0, 1.0, t)  # t-3 .. t
        a_scale = torch.ones(fa)
        a_scale[1:3], a_scale[3:5] = 1 / 50, 1 / 20
        l_scale = torch.ones(fl)
        l_scale[1:3] = 1 / 50
        self.register_buffer("a_scale", a_scale, persistent=False)
        self.register_buffer("l_scale", l_scale, persistent=False)
        self.register_buffer("t_agents", tfeat.view(1, 1, t, 1), persistent=False)
        self.register_buffer("p_lanes", torch.linspace(0.0, 1.0, cfg.lane_points).view(1, 1, -1, 1), persistent=False)

        def maps(ego_cols, agent_cols):
            # ego_cols / agent_cols: {output slot: (input feature, scale)}; slot 0 is_ego, 1 present, 5 t
            e_w, a_w = torch.zeros(fe, 6), torch.zeros(fa, 6)
            e_c, a_c = torch.zeros(t, 6), torch.zeros(t, 6)
            e_c[:, 0] = e_c[:, 1] = 1.0
            e_c[:, 5] = a_c[:, 5] = tfeat
            a_w[0, 1] = 1.0  # present
            for slot, (feat, scale) in ego_cols.items():
                e_w[feat, slot] = scale
            for slot, (feat, scale) in agent_cols.items():
                a_w[feat, slot] = scale
            return e_w, e_c, a_w, a_c

        dyn = {
            "velocity": maps({2: (0, 1 / 20), 4: (4, 1 / 5)}, {2: (3, 1 / 20), 3: (4, 1 / 20)}),
            "yaw": maps({2: (1, 1.0), 3: (2, 1.0), 4: (3, 1.0)}, {2: (5, 1.0), 3: (6, 1.0)}),
            "acceleration": maps({2: (4, 1 / 5), 3: (0, 1 / 20), 4: (5, 1.0)}, {}),
        }
        for name, (e_w, e_c, a_w, a_c) in dyn.items():
            for part, value in (("ego_w", e_w), ("ego_c", e_c), ("agent_w", a_w), ("agent_c", a_c)):
                self.register_buffer(f"{name}_{part}", value, persistent=False)
        dv_w = torch.zeros(2, 6)
        dv_w[0, 2] = dv_w[1, 3] = 1 / 5
        self.register_buffer("dv_w", dv_w, persistent=False)
        ref_w, ref_c = torch.zeros(fr, 6), torch.zeros(6)
        ref_w[0, 1], ref_w[1, 2], ref_w[2, 3], ref_c[0] = 1.0, 1 / 50, 1 / 50, 1.0
        lane_w = torch.zeros(fl, 6)
        for i, scale in enumerate([1.0, 1 / 50, 1 / 50, 1.0, 1.0]):
            lane_w[i, i + 1] = scale
        self.register_buffer("ref_w", ref_w, persistent=False)
        self.register_buffer("ref_c", ref_c, persistent=False)
        self.register_buffer("lane_w", lane_w, persistent=False)

    def _track(self, name: str, obs, extra=None) -> torch.Tensor:
        w = {p: getattr(self, f"{name}_{p}") for p in ("ego_w", "ego_c", "agent_w", "agent_c")}
        ego = obs["ego"] @ w["ego_w"] + w["ego_c"]  # [B, T, 6]
        agents = obs["agents"] @ w["agent_w"] + w["agent_c"]  # [B, K, T, 6]
        if extra is not None:
            agents = agents + extra
        return torch.cat([ego, agents.flatten(1, 2)], 1)  # [B, T + K·T, 6]

    def build(self, name: str, obs: dict[str, torch.Tensor], bev: torch.Tensor) -> torch.Tensor:
        if name == "tracking":
            a = obs["agents"] * self.a_scale
            return torch.cat([a, self.t_agents.expand(*a.shape[:3], 1)], -1).flatten(1, 2)
        if name == "mapping":
            ln = obs["map"] * self.l_scale
            return torch.cat([ln, self.p_lanes.expand(*ln.shape[:3], 1)], -1).flatten(1, 2)
        if name in ("velocity", "yaw"):
            return self._track(name, obs)
        if name == "acceleration":
            v = obs["agents"][..., 3:5]  # [B, K, T, 2]
            dv = torch.cat([torch.zeros_like(v[:, :, :1]), v[:, :, 1:] - v[:, :, :-1]], 2)
            return self._track(name, obs, dv @ self.dv_w)
        if name == "reference_point":
            ref = obs["ref_points"] @ self.ref_w + self.ref_c  # [B, R, 6]
            lanes = (obs["map"] @ self.lane_w).flatten(1, 2)  # [B, M·P, 6]
            return torch.cat([ref, lanes], 1)
        if name == "bev":
            return bev
        if name == "command":
            cmd = obs["command"][:, None, :].expand(-1, bev.shape[1], -1)
            return torch.cat([bev, cmd], -1)
        raise KeyError(name)

    def lazy(self, obs, bev) -> "_LazyTokens":
        return _LazyTokens(self, obs, bev)

    def forward(self, obs, bev) -> dict[str, torch.Tensor]:
        return {name: self.build(name, obs, bev) for name in EXPERT_NAMES}


class _LazyTokens:
    """Mapping expert name -> its modality tokens, built on first access."""

    def __init__(self, tokenizer: ModalityTokenizer, obs, bev):
        self._tok, self._obs, self._bev, self._cache = tokenizer, obs, bev, {}

    def __getitem__(self, name: str) -> torch.Tensor:
        if name not in self._cache:
            self._cache[name] = self._tok.build(name, self._obs, self._bev)
        return self._cache[name]


# --------------------------------------------------------------------------------------------
class SparseExpert(nn.Module):
    """One sparse expert (paper eq. interaction): its modality embedding F_expert = Norm(FC(x))
    (refined by a token MLP only with ``expert_token_mlp``), fused with the ego query by sparse
    MHCA(F_ego, F_expert, F_expert) (followed by an FFN only with ``expert_ffn``). Returns the
    expert's update F̄_expert [b, L, d] (residual branch only; the MoSE adds the weighted sum of
    the updates to F_ego)."""

    def __init__(self, name: str, in_features: int, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.name = name
        self.pattern = cfg.expert_pattern(name)
        self.embed = nn.Linear(in_features, d)
        self.modality_norm = nn.LayerNorm(d)  # modality-specific normalisation
        if cfg.expert_token_mlp:  # not in the paper (ModelConfig.expert_token_mlp)
            self.token_norm = nn.LayerNorm(d)
            self.token_mlp = _ffn(d, cfg.expert_ffn_mult)
        else:
            self.token_mlp = None
        self.query_norm = nn.LayerNorm(d)
        # C_i by what the tokens stand for (block: own track / polyline; sliding: the ego's history)
        self.attn = CrossAttention(d, cfg.heads, self.pattern, block_size=cfg.block_size, window=cfg.window,
                                   topk=cfg.topk_keys, key_sets=cfg.expert_key_sets(name))
        if cfg.expert_ffn:  # not in eq. interaction; kept by default (ModelConfig.expert_ffn)
            self.ffn_norm = nn.LayerNorm(d)
            self.ffn = _ffn(d, cfg.expert_ffn_mult)
        else:
            self.ffn = None

    def keys(self, tokens: torch.Tensor) -> torch.Tensor:
        """F_expert = Norm(FC(x)) (eq. interaction's embedding; + token MLP with
        ``expert_token_mlp``): [b, Lm, F_m] -> [b, Lm, d]."""
        x = self.modality_norm(self.embed(tokens))
        return x if self.token_mlp is None else x + self.token_mlp(self.token_norm(x))

    def forward(self, f_ego: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        x = self.keys(tokens)  # F_expert [b, Lm, d]
        h = self.attn(self.query_norm(f_ego), x)  # MHCA(F_ego, F_expert, F_expert)  [b, L, d]  (eq. interaction)
        return self._refine(f_ego, h)

    def forward_pairs(self, f_tok: torch.Tensor, positions: torch.Tensor, tokens: torch.Tensor,
                      rows: torch.Tensor) -> torch.Tensor:
        """The same update for single F_ego tokens (per-token routing): f_tok [P, d] at query
        ``positions`` [P] of the samples ``rows`` [P] into ``tokens`` [B', Lm, F_m] -> [P, d]."""
        x = self.keys(tokens)  # [B', Lm, d]  once per sample that has a routed token
        h = self.attn.pairs(self.query_norm(f_tok), x, rows, positions)  # [P, d]
        return self._refine(f_tok, h)

    def _refine(self, query: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """F̄_expert: the MHCA output h itself (paper), or h + FFN(Norm(query + h)) with ``expert_ffn``."""
        return h if self.ffn is None else h + self.ffn(self.ffn_norm(query + h))


class MixtureOfSparseExperts(nn.Module):
    """Router + eight sparse experts with real sparse dispatch (paper eqs. gating, Router, MoE).

        F_motion = Σ_{i ∈ TopK} R(F_ego)_i · F̄_expert_i                                    (MoE)

    ``routing="sample"``: one gate decision per sample on LayerNorm(mean_L F_ego) [B, d]; per
    sample only its top-k experts run (samples grouped by expert, ``index_select``, run, weighted,
    ``index_add``). ``routing="token"``: the gate acts on every token of LayerNorm(F_ego)
    [B, L, d] as in eq. ``gating``; per expert only its (sample, token) pairs run the query side
    (projection, sparse attention over that token's C_i, FFN), the key side (embedding, token MLP,
    K/V) once per sample that has a routed token. ``use_router=False`` (the paper's "without
    router" ablation): all N experts on every token with the equal weight 1/N, no gate parameters.

    The routing outputs are per sample, [B, N], in both modes: in token mode ``probs``,
    ``weights``, ``logits`` are the means over the L tokens, ``mask`` the share of the sample's
    tokens routed to each expert (0/1 in sample mode) and ``entropy`` the mean token entropy, so
    the switch loss on them equals the switch loss over tokens (:func:`switch_loss`)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d, n = cfg.d_model, cfg.num_experts
        feats = modality_token_features(cfg)
        self.experts = nn.ModuleDict({name: SparseExpert(name, feats[name], cfg) for name in EXPERT_NAMES})
        self.top_k, self.use_router, self.routing = cfg.top_k, cfg.use_router, cfg.routing
        self.num_experts = n
        if self.use_router:
            self.router_norm = nn.LayerNorm(d)
            self.w_gate = nn.Parameter(torch.randn(d, n) / math.sqrt(d))  # W_gate [d, N]
            self.w_noise = nn.Parameter(torch.zeros(d, n))  # W_noise [d, N]
        self.noise_enabled = cfg.noisy_gating
        self.noise_epsilon = cfg.noise_epsilon

    def gate(self, f_ego: torch.Tensor) -> GateOutput:
        """Gate per sample ([B, N] fields) or per token ([B·L, N] fields, token-major)."""
        if not self.use_router:  # equal weight 1/N on every expert, nothing learnt
            b = f_ego.shape[0]
            probs = f_ego.new_full((b, self.num_experts), 1.0 / self.num_experts)
            mask = torch.ones_like(probs)
            idx = torch.arange(self.num_experts, device=f_ego.device).expand(b, -1)
            return GateOutput(torch.zeros_like(probs), probs, idx, probs, probs, mask, routing_stats(probs, mask))
        x = self.router_norm(f_ego.flatten(0, 1) if self.routing == "token" else f_ego.mean(1))  # [B·L | B, d]
        return noisy_top_k_gate(x, self.w_gate, self.w_noise, self.top_k, training=self.training,
                                noise=self.noise_enabled, noise_epsilon=self.noise_epsilon)

    def forward(self, f_ego: torch.Tensor, tokens) -> tuple[torch.Tensor, GateOutput]:
        """f_ego [B, L, d]; tokens: mapping expert name -> raw modality tokens [B, L_m, F_m]
        (a :class:`_LazyTokens` so that unselected modalities are never built). Returns
        F_motion [B, L, d] and the per-sample routing outputs."""
        gate = self.gate(f_ego)
        if self.use_router and self.routing == "token":
            return self._dispatch_tokens(f_ego, tokens, gate), self._per_sample(gate, f_ego.shape[0])
        return self._dispatch_samples(f_ego, tokens, gate), gate

    def _dispatch_samples(self, f_ego, tokens, gate: GateOutput) -> torch.Tensor:
        bsz = f_ego.shape[0]
        out = None  # F_motion [B, L, d]
        mask_t = gate.mask.t()  # [N, B]
        counts = mask_t.sum(1).long().tolist()  # samples per expert
        samples = mask_t.nonzero()[:, 1]  # (expert, sample) pairs, sorted by expert then sample
        weights_t = gate.weights.t()  # [N, B]
        start = 0
        for e, (name, expert) in enumerate(self.experts.items()):
            cnt = counts[e]
            if cnt == 0:
                continue
            if cnt == bsz:  # everyone: no gather needed
                y = expert(f_ego, tokens[name]) * weights_t[e, :, None, None]
                out = y if out is None else out.add_(y)
            else:
                idx = samples[start:start + cnt]  # [cnt]
                y = expert(f_ego.index_select(0, idx), tokens[name].index_select(0, idx))
                y = y * weights_t[e].index_select(0, idx)[:, None, None]
                if out is None:
                    out = torch.zeros_like(f_ego)
                out.index_add_(0, idx, y)
            start += cnt
        return torch.zeros_like(f_ego) if out is None else out

    def _dispatch_tokens(self, f_ego, tokens, gate: GateOutput) -> torch.Tensor:
        bsz, length, d = f_ego.shape
        flat = f_ego.reshape(bsz * length, d)  # [B·L, d]
        out = torch.zeros_like(flat)
        mask_t, weights_t = gate.mask.t(), gate.weights.t()  # [N, B·L]
        for e, (name, expert) in enumerate(self.experts.items()):
            tok = mask_t[e].nonzero().squeeze(1)  # [P] routed tokens, b·L + l
            if tok.numel() == 0:
                continue
            sample, positions = tok // length, tok % length  # [P]
            used, rows = torch.unique(sample, return_inverse=True)  # samples with a routed token
            y = expert.forward_pairs(flat.index_select(0, tok), positions, tokens[name].index_select(0, used), rows)
            out.index_add_(0, tok, y * weights_t[e].index_select(0, tok)[:, None])
        return out.view(bsz, length, d)

    @staticmethod
    def _per_sample(gate: GateOutput, bsz: int) -> GateOutput:
        # token-level fields [B·L, N] -> per-sample means [B, N] (see the class docstring)
        mean = lambda x: x.view(bsz, -1, x.shape[-1]).mean(1)  # noqa: E731
        probs, mask = mean(gate.probs), mean(gate.mask)
        stats = routing_stats(probs, mask)
        stats["entropy"] = gate.stats["entropy"].view(bsz, -1).mean(1)
        stats["mean_entropy"] = stats["entropy"].mean()
        top_w, top_i = mean(gate.weights).topk(gate.topk_idx.shape[-1], dim=-1)
        return GateOutput(mean(gate.logits), probs, top_i, top_w, mean(gate.weights), mask, stats)

"""Validated model configuration shared by Expert-ADS and DenseADS (stored in checkpoints as JSON)."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

__all__ = ["ModelConfig", "EXPERT_NAMES", "EXPERT_GROUPS"]

# The eight sparse experts of the MoSE, in router-output order, and their attention patterns.
EXPERT_NAMES = ("tracking", "mapping", "velocity", "yaw", "acceleration", "reference_point", "bev", "command")
EXPERT_GROUPS = {
    "environmental": ("tracking", "mapping"),  # block-wise attention
    "ego_state": ("velocity", "yaw", "acceleration"),  # sliding-window attention
    "navigation": ("reference_point", "bev", "command"),  # global top-k attention
}
GROUP_PATTERN = {"environmental": "block", "ego_state": "sliding", "navigation": "topk"}


@dataclass
class ModelConfig:
    """Everything needed to rebuild a model. Observation sizes default to docs/CONTRACTS.md."""

    kind: str = "expert"  # "expert" (Expert-ADS) | "dense" (DenseADS baseline)
    # ---- observation (docs/CONTRACTS.md) ----
    history: int = 4  # T frames
    bev_channels: int = 4  # C
    bev_height: int = 32  # H
    bev_width: int = 32  # W
    num_agents: int = 8  # K
    agent_features: int = 7  # [present, x, y, vx, vy, cos h, sin h]
    num_lanes: int = 6  # M
    lane_points: int = 12  # P
    lane_features: int = 5  # [valid, x, y, cos h, sin h]
    ego_features: int = 6  # [speed, cos h, sin h, yaw rate, accel, lateral offset]
    num_commands: int = 4
    num_ref_points: int = 5  # R
    ref_point_features: int = 3  # [valid, x, y]
    num_actions: int = 5
    num_waypoints: int = 3  # 1, 2, 3 s
    # ---- sizes ----
    d_model: int = 64
    heads: int = 4
    ffn_mult: int = 2  # FFN width of the shared trunk (query transformers, DenseADS block)
    expert_ffn_mult: int = 4  # FFN width inside each expert (the query FFN and the token MLP, when on)
    # False (the paper's expert, eq. interaction): F_expert = Norm(FC(x)). True: + a per-token MLP
    # (4d wide) on the modality tokens, the expert of checkpoints written before 2026-12-20; it runs
    # on the 32-77 key tokens of every sample and was about a third of a PPO update's compute.
    expert_token_mlp: bool = False
    # True (default): the expert's update is MHCA(F_ego, F_expert, F_expert) followed by a pre-norm
    # FFN (4d wide) on F_ego + MHCA, as in a transformer block. False: the MHCA output alone, the
    # paper's eq. interaction to the letter; 15 % less forward compute, but it drove worse in the
    # A/B of results/expert_ffn_full (collisions 63 % against 45 %, docs/model.md).
    expert_ffn: bool = True
    bev_hidden: int = 16  # first CNN stage width (second is 2x)
    num_ego_embed: int = 2  # learnable embedding tokens of the ego query
    planner_hidden: int = 128
    planner_ego_status: bool = True  # planner also sees the current ego state + command (VAD's "ego status")
    # ---- Perception Adapter ----
    use_pa: bool = True
    tau: int = 32  # soft top-tau channel mass
    pa_epsilon: float = 0.05
    pa_iters: int = 50
    pa_mlp: bool = True
    pa_residual: bool = True
    pa_regularizer: str = "shannon"  # soft top-tau entropy: "shannon" (Lei et al., the paper) | "binary"
    # ---- MoSE ----
    num_experts: int = 8
    top_k: int = 4
    use_router: bool = True  # False: all N experts with equal weight 1/N, no gate parameters
    routing: str = "sample"  # "sample": one decision per sample (mean of F_ego) | "token": per F_ego token (paper eq. gating)
    noisy_gating: bool = True  # noise only in training mode (BC); PPO turns it off
    noise_epsilon: float = 1e-2
    sparse_attention: bool = True  # False: every expert uses dense attention
    block_size: int = 8  # generic block pattern only; the environmental experts' blocks are tracks / polylines
    window: int = 4  # ego-state experts: ego token e sees ego steps |t - c(e)| <= window, agent a its last window+1 steps
    topk_keys: int = 8
    # ---- heads ----
    waypoint_scale: float = 20.0  # [m] per unit of the waypoint head's output
    masked_logit: float = -1e9

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> "ModelConfig":
        def bad(name: str, expected: str) -> None:
            raise ValueError(f"ModelConfig.{name}={getattr(self, name)!r}: expected {expected}")

        if self.kind not in ("expert", "dense"):
            bad("kind", "'expert' or 'dense'")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type in ("bool", bool) and not isinstance(v, bool):
                bad(f.name, "a bool")
            if f.type in ("int", int) and (isinstance(v, bool) or not isinstance(v, int)):
                bad(f.name, "an int")
            if f.type in ("float", float) and (isinstance(v, bool) or not isinstance(v, (int, float))):
                bad(f.name, "a number")
        positive = ["history", "bev_channels", "bev_height", "bev_width", "num_agents", "agent_features",
                    "num_lanes", "lane_points", "lane_features", "ego_features", "num_commands",
                    "num_ref_points", "ref_point_features", "num_actions", "num_waypoints", "d_model",
                    "heads", "ffn_mult", "expert_ffn_mult", "bev_hidden", "num_ego_embed", "planner_hidden", "tau", "pa_iters",
                    "num_experts", "top_k", "block_size", "topk_keys"]
        for name in positive:
            if getattr(self, name) <= 0:
                bad(name, "a positive integer")
        for name in ("pa_epsilon", "noise_epsilon", "waypoint_scale"):
            if not getattr(self, name) > 0:
                bad(name, "a positive number")
        if self.pa_regularizer not in ("shannon", "binary"):
            bad("pa_regularizer", "'shannon' or 'binary'")
        if self.routing not in ("sample", "token"):
            bad("routing", "'sample' or 'token'")
        if self.window < 0:
            bad("window", "an integer >= 0")
        if self.d_model % self.heads:
            bad("d_model", f"a multiple of heads={self.heads}")
        if self.tau > self.d_model:
            bad("tau", f"<= d_model={self.d_model} (the number of BEV channels to select)")
        if self.num_experts != len(EXPERT_NAMES):
            bad("num_experts", f"{len(EXPERT_NAMES)} (one per named expert: {', '.join(EXPERT_NAMES)})")
        if self.top_k > self.num_experts:
            bad("top_k", f"<= num_experts={self.num_experts}")
        if self.bev_height % 4 or self.bev_width % 4:
            bad("bev_height" if self.bev_height % 4 else "bev_width", "a multiple of 4 (two stride-2 convolutions)")
        if self.agent_features < 7:
            bad("agent_features", ">= 7 ([present, x, y, vx, vy, cos h, sin h])")
        if self.lane_features < 5:
            bad("lane_features", ">= 5 ([valid, x, y, cos h, sin h])")
        if self.ego_features < 6:
            bad("ego_features", ">= 6 ([speed, cos h, sin h, yaw rate, accel, lateral offset])")
        if self.ref_point_features < 3:
            bad("ref_point_features", ">= 3 ([valid, x, y])")
        if not self.masked_logit < 0:
            bad("masked_logit", "a negative number")
        return self

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | "ModelConfig") -> "ModelConfig":
        if isinstance(data, cls):
            return cls(**data.to_dict())
        if not isinstance(data, dict):
            # accept mappings such as omegaconf DictConfig
            try:
                data = dict(data)
            except TypeError as exc:
                raise ValueError(f"ModelConfig.from_dict: expected a mapping, got {type(data).__name__}") from exc
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"ModelConfig: unknown field(s) {unknown}; known fields: {sorted(names)}")
        values = dict(data)
        # JSON / YAML round trips turn 2.0 into 2 and vice versa: coerce numbers to the field type
        for f in dataclasses.fields(cls):
            if f.name in values:
                v = values[f.name]
                if f.type in ("float", float) and isinstance(v, int) and not isinstance(v, bool):
                    values[f.name] = float(v)
                if f.type in ("int", int) and isinstance(v, float) and v.is_integer():
                    values[f.name] = int(v)
        return cls(**values)

    @classmethod
    def from_json(cls, text: str) -> "ModelConfig":
        return cls.from_dict(json.loads(text))

    def replace(self, **changes: Any) -> "ModelConfig":
        return ModelConfig.from_dict({**self.to_dict(), **changes})

    def obs_shapes(self) -> dict[Any, tuple[int, ...]]:
        """Per-sample shape of every observation entry the model reads (docs/CONTRACTS.md)."""
        return {
            "bev": (self.history, self.bev_channels, self.bev_height, self.bev_width),
            "agents": (self.num_agents, self.history, self.agent_features),
            "map": (self.num_lanes, self.lane_points, self.lane_features),
            "ego": (self.history, self.ego_features),
            ("nav", "command"): (self.num_commands,),
            ("nav", "ref_points"): (self.num_ref_points, self.ref_point_features),
            "action_mask": (self.num_actions,),
        }

    def expert_pattern(self, name: str) -> str:
        """Attention pattern of a named expert (dense when sparse attention is switched off)."""
        if not self.sparse_attention:
            return "dense"
        for group, members in EXPERT_GROUPS.items():
            if name in members:
                return GROUP_PATTERN[group]
        raise KeyError(name)


    # ------------------------------------------------------------------ sparse patterns by meaning
    def query_layout(self) -> dict[str, range]:
        """Positions of the ego query F_ego's tokens: agent queries, lane queries, ego embeddings."""
        k, m = self.num_agents, self.num_lanes
        return {"agents": range(0, k), "lanes": range(k, k + m), "ego": range(k + m, k + m + self.num_ego_embed)}

    def expert_key_sets(self, name: str) -> tuple[tuple[int, ...], ...] | None:
        """C_i of every F_ego query of a block / sliding expert, by what the tokens stand for
        (docs/model.md, "Sparse patterns"); None for the global top-k and dense experts (C_i is
        chosen from all keys at run time). Key layouts are those of ``ModalityTokenizer``.

        tracking (block)   keys K·T, agent a's track at a·T..a·T+T-1. Agent query a -> its own
                           track; lane queries and ego tokens -> every agent's current state.
        mapping (block)    keys M·P, lane m's polyline at m·P..m·P+P-1. Lane query m -> its own
                           polyline; agent queries and ego tokens -> the first ⌈P/3⌉ points of
                           every lane (from 10 m behind to 5 m ahead: the lanes beside the ego).
        velocity / yaw / acceleration (sliding)
                           keys T + K·T, the ego track at 0..T-1, agent a's at T + a·T.. Ego token
                           e -> ego steps |t - c(e)| <= window, c(e) = ⌊(e+½)·T/E⌋ (the tokens
                           slide over the ego's history); agent query a -> the last window+1
                           steps of its own track; lane queries -> the last window+1 ego steps.
        """
        pattern = self.expert_pattern(name)
        if pattern not in ("block", "sliding"):
            return None
        t, k, m, p, w = self.history, self.num_agents, self.num_lanes, self.lane_points, self.window
        lay = self.query_layout()
        sets: list[tuple[int, ...]] = []
        if name == "tracking":
            current = tuple(a * t + t - 1 for a in range(k))
            sets += [tuple(range(a * t, a * t + t)) for a in range(k)]
            sets += [current] * (len(lay["lanes"]) + len(lay["ego"]))
        elif name == "mapping":
            near = tuple(ln * p + j for ln in range(m) for j in range(-(-p // 3)))
            sets += [near] * k
            sets += [tuple(range(ln * p, ln * p + p)) for ln in range(m)]
            sets += [near] * len(lay["ego"])
        else:  # ego-state experts: keys = ego track then the agents' tracks
            recent = range(max(0, t - 1 - w), t)
            sets += [tuple(t + a * t + j for j in recent) for a in range(k)]
            sets += [tuple(recent)] * m
            e = len(lay["ego"])
            for i in range(e):
                c = min(t - 1, int((i + 0.5) * t / e))
                sets.append(tuple(range(max(0, c - w), min(t, c + w + 1))))
        return tuple(sets)

"""What the parts of the project share: one definition each (docs/CONTRACTS.md).

Every module that needs an observation key, an observation shape, an output key, an action or a
skill group imports it from here. This module is the lowest layer: it imports nothing of the
project, so `expertad`, `policies`, `envs` and `trainers` can all use it.
"""

from __future__ import annotations

import enum

__all__ = [
    "Action",
    "ACTION_NAMES",
    "NUM_ACTIONS",
    "OBS_KEYS",
    "DEFAULT_OBS_SHAPES",
    "DENSE_OUT_KEYS",
    "AUX_OUT_KEYS",
    "ROUTING_KEYS",
    "EXPERT_OUT_KEYS",
    "SKILL_GROUPS",
    "key_name",
]


class Action(enum.IntEnum):
    """highway-env's DiscreteMetaAction, the 5 meta-actions every scenario uses (one per second)."""

    LANE_LEFT = 0
    IDLE = 1
    LANE_RIGHT = 2
    FASTER = 3
    SLOWER = 4


ACTION_NAMES: tuple[str, ...] = tuple(a.name for a in Action)
NUM_ACTIONS: int = len(Action)

# Model inputs (docs/CONTRACTS.md, "Observation"), in the order the model receives them.
OBS_KEYS: tuple = ("bev", "agents", "map", "ego", ("nav", "command"), ("nav", "ref_points"), "action_mask")
# Per-sample shapes of the default observation (envs.ObservationConfig defaults).
DEFAULT_OBS_SHAPES: dict = {
    "bev": (4, 4, 32, 32),  # [T, C, H, W]
    "agents": (8, 4, 7),  # [K, T, F]
    "map": (6, 12, 5),  # [M, P, F]
    "ego": (4, 6),  # [T, F]
    ("nav", "command"): (4,),  # one-hot
    ("nav", "ref_points"): (5, 3),  # [R, (valid, x, y)]
    "action_mask": (NUM_ACTIONS,),
}

# Model outputs: every model writes DENSE_OUT_KEYS (the planning / value outputs and the auxiliary
# prediction and perception outputs, AUX_OUT_KEYS); Expert-ADS adds the routing outputs.
AUX_OUT_KEYS: tuple[str, ...] = ("pred_agents", "perc_bev")  # [B,K,3,2] m, [B,2,H/4,W/4] logits
DENSE_OUT_KEYS: tuple[str, ...] = ("logits", "waypoints", "state_value") + AUX_OUT_KEYS
ROUTING_KEYS: tuple[str, ...] = ("router_logits", "router_probs", "expert_mask", "expert_weights", "routing_entropy")
EXPERT_OUT_KEYS: tuple[str, ...] = DENSE_OUT_KEYS + ROUTING_KEYS

# The paper's Table 2 skill groups; every scenario belongs to one (envs.scenarios).
SKILL_GROUPS: tuple[str, ...] = ("merge", "overtake", "emergency_brake", "give_way", "navigation")


def key_name(key) -> str:
    """'nav.command' for ('nav', 'command'): the JSON-friendly spelling used in checkpoints and messages."""
    return ".".join(key) if isinstance(key, tuple) else str(key)

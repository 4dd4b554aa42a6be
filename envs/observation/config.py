"""Sizes, feature counts, value ranges and `ObservationConfig` of the structured observation."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from expertad.contract import key_name
from expertad.errors import InputError

BEV_CHANNELS = 4
AGENT_FEATURES = 7  # without the turn intent (ObservationConfig.agent_intent adds INTENT_FEATURES)
INTENT_FEATURES = 3  # one-hot left, straight, right (envs/observation/intent.py)
MAP_FEATURES = 5
EGO_FEATURES = 6
N_COMMANDS = 4
REF_FEATURES = 3

STAMPS_ACROSS = 9  # drivable-area points across a lane

COMMAND_FOLLOW, COMMAND_LEFT, COMMAND_RIGHT, COMMAND_STRAIGHT = range(N_COMMANDS)

# Documented value ranges (also used as the observation spec bounds).
POSITION_CLIP = 100.0  # [m]
VELOCITY_CLIP = 50.0  # [m/s]
SPEED_CLIP = 40.0  # [m/s], highway-env's Vehicle.MAX_SPEED
YAW_RATE_CLIP = math.pi  # [rad/s]: a wrapped heading change over one 1 s policy step
ACCEL_CLIP = 20.0  # [m/s²]
LATERAL_OFFSET_CLIP = 10.0  # [m]


@dataclass(frozen=True)
class ObservationConfig:
    """Sizes and resolutions of the structured observation (defaults = docs/CONTRACTS.md)."""

    history: int = 4  # T: frames t-T+1..t, one policy step apart
    bev_rows: int = 32  # H
    bev_cols: int = 32  # W
    bev_x_range: tuple[float, float] = (-16.0, 48.0)  # [m] ego x of row 0's rear edge, last row's front edge
    bev_y_range: tuple[float, float] = (16.0, -16.0)  # [m] ego y of col 0's left edge, last col's right edge
    bev_velocity_scale: float = 20.0  # [m/s] relative velocity divisor before clipping to [-1, 1]
    agents_count: int = 8  # K
    map_lanes: int = 6  # M
    map_points: int = 12  # P
    map_start: float = -10.0  # [m] along the lane from the ego's projection
    map_spacing: float = 5.0  # [m]
    ref_points: int = 5  # R
    ref_spacing: float = 10.0  # [m] first reference point and the spacing between them
    lane_sample_spacing: float = 1.0  # [m] cached centre-line resolution
    map_radius: float = 60.0  # [m] lanes and vehicles farther than this from the ego are not drawn
    tile_size: float = 50.0  # [m] spatial bucket of the lane-sample cache
    # True: each agent row also holds the vehicle's turn intent, one-hot (left, straight, right), as a turn
    # indicator shows it (envs/observation/intent.py); agents [K, T, 10] instead of [K, T, 7]. Off by default:
    # the observation of docs/CONTRACTS.md and of every shipped checkpoint and dataset.
    agent_intent: bool = False

    def __post_init__(self) -> None:
        for name in ("history", "bev_rows", "bev_cols", "agents_count", "map_lanes", "map_points", "ref_points"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"ObservationConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("bev_velocity_scale", "map_spacing", "ref_spacing", "lane_sample_spacing", "map_radius", "tile_size"):
            if not float(getattr(self, name)) > 0:
                raise InputError(f"ObservationConfig.{name} must be > 0, got {getattr(self, name)!r}")

    @property
    def agent_features(self) -> int:
        """F of `agents`: 7, or 10 with the turn intent."""
        return AGENT_FEATURES + (INTENT_FEATURES if self.agent_intent else 0)

    @classmethod
    def from_shapes(cls, shapes: Mapping[Any, Sequence[int]]) -> "ObservationConfig":
        """The config whose observation has these per-sample shapes (a checkpoint's `obs_spec`, a
        dataset's fields; keys as tuples or dotted names): the sizes, and the turn intent from the agents'
        feature count. Resolutions and ranges are the defaults (shapes do not record them). InputError
        for shapes no config gives."""
        s = {key_name(k): tuple(int(x) for x in v) for k, v in shapes.items()}
        need = {"bev": 4, "agents": 3, "map": 3, "ego": 2, "nav.ref_points": 2}
        for name, ndim in need.items():
            if name not in s or len(s[name]) != ndim:
                raise InputError(f"observation shapes: {name!r} is {s.get(name)!r}, expected {ndim} sizes")
        t, channels, rows, cols = s["bev"]
        k, t_agents, f_agents = s["agents"]
        intents = {AGENT_FEATURES: False, AGENT_FEATURES + INTENT_FEATURES: True}
        if f_agents not in intents:
            raise InputError(f"observation shapes: agents has {f_agents} features, expected {AGENT_FEATURES} "
                             f"or {AGENT_FEATURES + INTENT_FEATURES} (with the turn intent)")
        config = cls(history=t, bev_rows=rows, bev_cols=cols, agents_count=k, map_lanes=s["map"][0],
                     map_points=s["map"][1], ref_points=s["nav.ref_points"][0], agent_intent=intents[f_agents])
        got = {key_name(k): v for k, v in config.shapes.items()}
        wrong = {name: (s[name], got[name]) for name in got if name in s and s[name] != got[name]}
        if wrong:
            raise InputError("observation shapes no ObservationConfig gives: "
                             + "; ".join(f"{n} {list(a)} (would be {list(b)})" for n, (a, b) in wrong.items()))
        return config

    @property
    def shapes(self) -> dict[Any, tuple[int, ...]]:
        """Key -> shape of every observation field (nested keys as tuples)."""
        return {
            "bev": (self.history, BEV_CHANNELS, self.bev_rows, self.bev_cols),
            "agents": (self.agents_count, self.history, self.agent_features),
            "map": (self.map_lanes, self.map_points, MAP_FEATURES),
            "ego": (self.history, EGO_FEATURES),
            ("nav", "command"): (N_COMMANDS,),
            ("nav", "ref_points"): (self.ref_points, REF_FEATURES),
        }

"""Sizes, feature counts, value ranges and `ObservationConfig` of the structured observation."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from expertad.errors import InputError

BEV_CHANNELS = 4
AGENT_FEATURES = 7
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

    def __post_init__(self) -> None:
        for name in ("history", "bev_rows", "bev_cols", "agents_count", "map_lanes", "map_points", "ref_points"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"ObservationConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("bev_velocity_scale", "map_spacing", "ref_spacing", "lane_sample_spacing", "map_radius", "tile_size"):
            if not float(getattr(self, name)) > 0:
                raise InputError(f"ObservationConfig.{name} must be > 0, got {getattr(self, name)!r}")

    @property
    def shapes(self) -> dict[Any, tuple[int, ...]]:
        """Key -> shape of every observation field (nested keys as tuples)."""
        return {
            "bev": (self.history, BEV_CHANNELS, self.bev_rows, self.bev_cols),
            "agents": (self.agents_count, self.history, AGENT_FEATURES),
            "map": (self.map_lanes, self.map_points, MAP_FEATURES),
            "ego": (self.history, EGO_FEATURES),
            ("nav", "command"): (N_COMMANDS,),
            ("nav", "ref_points"): (self.ref_points, REF_FEATURES),
        }

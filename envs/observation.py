"""The structured observation (docs/CONTRACTS.md, "Observation"), built from highway-env's road state.

Everything is expressed in the *current ego frame*: origin at the ego's centre, x forward, y to the
driver's left, metres. highway-env's world frame draws y downwards (lane 0 is the leftmost lane and
has the smallest y), so the driver's left is the world's clockwise side; the ego frame here is the
mirror image that makes "y left" true on screen. Relative headings follow the same convention:
positive = pointing to the ego's left.

Cost: lane centre-lines are static within an episode, so they are sampled once per reset (world frame,
every `lane_sample_spacing` m) and bucketed into square tiles; each step only gathers the tiles near the
ego and transforms/rasterises with numpy. `ObservationBuilder.build` is the only per-step entry point.

Fields (float32, shapes with the default `ObservationConfig`):

- `bev` [T=4, C=4, H=32, W=32]: rows = ego x from -16 m (row 0, rear) to +48 m in 2 m cells, cols = ego y
  from +16 m (col 0, left) to -16 m in 1 m cells. Channels: 0 occupancy {0, 1} of other vehicles' and
  obstacles' footprints; 1 relative longitudinal velocity (v_other - v_ego, ego x axis) / 20 m/s clipped
  to [-1, 1] on occupied cells; 2 the same for the lateral (ego y) component; 3 drivable area {0, 1}
  (within half a lane width of a lane centre-line). Every frame t-3..t is drawn in the current ego frame.
- `agents` [K=8, T=4, F=7]: the K nearest other vehicles at t (sorted by distance), over frames t-3..t:
  [present {0, 1}, x m, y m, vx m/s, vy m/s, cos h, sin h] in the current ego frame (v is the agent's own
  velocity expressed in ego axes, not relative). x, y clipped to [-100, 100] m, v to [-50, 50] m/s.
  Absent rows (no vehicle, or the vehicle was not there in that frame) are all zero.
- `map` [M=6, P=12, F=5]: the M lanes nearest the ego (within `map_radius` m); per lane P centre-line
  points every 5 m from -10 m to +45 m along the lane, measured from the ego's projection onto it:
  [valid {0, 1}, x m, y m, cos h, sin h]; x, y clipped to [-100, 100] m. Points beyond a lane's ends and
  missing lanes are all zero.
- `ego` [T=4, F=6]: [speed m/s in [-40, 40], cos h, sin h (heading relative to the current heading),
  yaw rate rad/s in [-pi, pi] (per policy step), acceleration m/s² in [-20, 20] (speed change per policy
  step), lateral offset from the lane centre m in [-10, 10] (positive = left of centre)].
- `nav`: `command` [4] one-hot (0 follow lane, 1 turn left, 2 turn right, 3 go straight — decided by the
  heading change between the ego's lane and the end of its planned route; routes only exist in the
  intersection and roundabout; in the exit scenario envs.make's wrapper sets it per step: 2 "turn right"
  while the exit is near ahead and the ego is not in the exit lane yet); `ref_points` [R=5, 3]: [valid {0, 1}, x m, y m] on the route ahead at
  10, 20, ..., 50 m (following the ego's target lane, then its planned route), clipped to [-100, 100] m.

Besides the observation, `build` returns world-frame facts the episode bookkeeping needs:
`ego_world` [3] (x m, y m, heading rad), `agents_world` [K, 3] (x, y, heading of the agents in `agents`
slot order, zeros where absent) and `agent_ids` [K] int64 (stable per-vehicle id within an episode, -1
where absent).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

N_ACTIONS = 5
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
                raise ValueError(f"ObservationConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("bev_velocity_scale", "map_spacing", "ref_spacing", "lane_sample_spacing", "map_radius", "tile_size"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"ObservationConfig.{name} must be > 0, got {getattr(self, name)!r}")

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


def _clamp(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)


def _clip(x: np.ndarray, bound: float) -> np.ndarray:
    """np.clip(x, -bound, bound) in place, without np.clip's dispatch overhead (x is a fresh array)."""
    np.minimum(x, bound, out=x)
    np.maximum(x, -bound, out=x)
    return x


def wrap_to_pi(angle: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class EgoFrame:
    """World (highway-env, y drawn downwards) -> ego frame (x forward, y left) for one ego pose."""

    def __init__(self, x: float, y: float, heading: float) -> None:
        self.origin = np.array([x, y], dtype=np.float64)
        self.heading = float(heading)
        self.cos, self.sin = math.cos(heading), math.sin(heading)
        # row-vector form of x_e = dx cos + dy sin, y_e = dx sin - dy cos (a rotation and a mirror: y left)
        self._rotation = np.array([[self.cos, self.sin], [self.sin, -self.cos]])
        self._offset = self.origin @ self._rotation

    def points(self, xy: np.ndarray) -> np.ndarray:
        """[..., 2] world positions [m] -> [..., 2] ego-frame positions [m]."""
        return xy @ self._rotation - self._offset

    def xy(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World x, y arrays [m] -> ego-frame x, y arrays (as `points`, on separate contiguous coordinates:
        numpy's broadcasting over a trailing axis of 2 is several times slower)."""
        return x * self.cos + y * self.sin - self._offset[0], x * self.sin - y * self.cos - self._offset[1]

    def vectors(self, vxy: np.ndarray) -> np.ndarray:
        """[..., 2] world vectors (e.g. velocities [m/s]) -> ego-frame vectors."""
        return vxy @ self._rotation

    def headings(self, heading: np.ndarray) -> np.ndarray:
        """World headings [rad] -> headings relative to the ego, positive = to the ego's left."""
        if not isinstance(heading, np.ndarray):
            return -wrap_to_pi(np.asarray(heading) - self.heading)
        rel = heading - self.heading  # (the same operations as wrap_to_pi, in place)
        rel += np.pi
        rel %= 2 * np.pi
        rel -= np.pi
        return np.negative(rel, out=rel)


@functools.cache
def _straight_lane() -> type:
    from highway_env.road.lane import StraightLane

    return StraightLane


def _sample_lane(lane: Any, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre-line world positions [n, 2] (m) and headings [n] (rad) of `lane` at longitudinal `s` (m)."""
    from highway_env.road.lane import CircularLane, SineLane, StraightLane

    if isinstance(lane, SineLane):
        lateral = lane.amplitude * np.sin(lane.pulsation * s + lane.phase)
        xy = lane.start + s[:, None] * lane.direction + lateral[:, None] * lane.direction_lateral
        heading = lane.heading + np.arctan(lane.amplitude * lane.pulsation * np.cos(lane.pulsation * s + lane.phase))
        return xy, heading
    if type(lane) is StraightLane:
        xy = lane.start + s[:, None] * lane.direction
        return xy, np.full(s.shape, lane.heading)
    if isinstance(lane, CircularLane):
        phi = lane.direction * s / lane.radius + lane.start_phase
        xy = lane.center + lane.radius * np.stack((np.cos(phi), np.sin(phi)), axis=-1)
        return xy, phi + np.pi / 2 * lane.direction
    # Any other lane geometry (spline lanes): the generic, slower per-point API.
    xy = np.array([lane.position(float(v), 0.0) for v in s], dtype=np.float64).reshape(-1, 2)
    heading = np.array([lane.heading_at(float(v)) for v in s], dtype=np.float64)
    return xy, heading


class LaneCache:
    """Every lane of a road network sampled along its centre-line, bucketed into square tiles."""

    def __init__(self, network: Any, spacing: float, tile_size: float) -> None:
        self.spacing = spacing
        self.tile_size = tile_size
        self.lane_keys: list[tuple] = []
        self.lanes: list[Any] = []
        xy_parts, heading_parts, s_parts, offsets, widths, lengths = [], [], [], [0], [], []
        for _from, tos in network.graph.items():
            for _to, lanes in tos.items():
                for lane_id, lane in enumerate(lanes):
                    length = float(lane.length)
                    s = np.arange(0.0, length + 1e-6, spacing)
                    xy, heading = _sample_lane(lane, s)
                    self.lane_keys.append((_from, _to, lane_id))
                    self.lanes.append(lane)
                    xy_parts.append(xy)
                    heading_parts.append(heading)
                    s_parts.append(s)
                    offsets.append(offsets[-1] + len(s))
                    widths.append(float(lane.width_at(0.0)))
                    lengths.append(length)
        self.index_of = {key: i for i, key in enumerate(self.lane_keys)}
        self.xy = np.concatenate(xy_parts) if xy_parts else np.zeros((0, 2))  # [N, 2] m
        self.heading = np.concatenate(heading_parts) if heading_parts else np.zeros(0)  # [N] rad
        self.s = np.concatenate(s_parts) if s_parts else np.zeros(0)  # [N] m
        self.offsets = np.asarray(offsets, dtype=np.int64)  # [L + 1]
        self.widths = np.asarray(widths)  # [L] m
        self.lengths = np.asarray(lengths)  # [L] m
        self.lane_of = np.repeat(np.arange(len(self.lanes)), np.diff(self.offsets))  # [N]
        self.normal = np.stack((-np.sin(self.heading), np.cos(self.heading)), axis=-1)  # [N, 2] world "right"
        # Drivable-area stamps: per sample, points across the lane every ~0.5 m (a 4 m lane: 9 points) [N, A, 2].
        across = self.widths[self.lane_of][:, None] * np.linspace(-0.5, 0.5, STAMPS_ACROSS)[None, :]  # [N, A] m
        self.stamps = self.xy[:, None, :] + across[..., None] * self.normal[:, None, :]
        # the same as contiguous per-coordinate arrays (per-step transforms run on these) [N] / [N, A] m
        self.x, self.y = np.ascontiguousarray(self.xy[:, 0]), np.ascontiguousarray(self.xy[:, 1])
        self.stamp_x = np.ascontiguousarray(self.stamps[..., 0])
        self.stamp_y = np.ascontiguousarray(self.stamps[..., 1])
        # how far a sample's stamps reach from its centre, + 1 m margin (BEV window pre-filter) [N] m
        self.margin = 0.5 * self.widths[self.lane_of] + 1.0
        self.max_margin = float(self.margin.max()) if len(self.margin) else 1.0
        self.n_samples = np.diff(self.offsets)  # [L]
        self.length_hi = self.lengths + 1e-6  # [L] m, last valid s of each lane (map points)
        tiles = np.floor(self.xy / tile_size).astype(np.int64)
        keys = tiles[:, 0] * 1_000_003 + tiles[:, 1]
        self._order = np.argsort(keys, kind="stable")
        sorted_keys = keys[self._order]
        unique, starts = np.unique(sorted_keys, return_index=True)
        ends = np.append(starts[1:], len(sorted_keys))
        self._tiles = {int(k): (int(a), int(b)) for k, a, b in zip(unique, starts, ends)}
        # tile block (x0, x1, y0, y1) -> (sample indices, their positions); the ego stays in a block for many steps
        self._blocks: dict[tuple[int, int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _block(self, key: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        block = self._blocks.get(key)
        if block is None:
            x0, x1, y0, y1 = key
            parts = []
            for ix in range(x0, x1 + 1):
                for iy in range(y0, y1 + 1):
                    span = self._tiles.get(ix * 1_000_003 + iy)
                    if span is not None:
                        parts.append(self._order[span[0] : span[1]])
            idx = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
            block = self._blocks[key] = (idx, self.x[idx], self.y[idx])
        return block

    def near_d2(self, position: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the samples within `radius` m of `position` (world), and their squared distances [m²]."""
        t = self.tile_size
        px, py = float(position[0]), float(position[1])
        key = (
            math.floor((px - radius) / t), math.floor((px + radius) / t),
            math.floor((py - radius) / t), math.floor((py + radius) / t),
        )
        idx, x, y = self._block(key)
        dx = x - px
        dy = y - py
        dx *= dx
        dy *= dy
        dx += dy  # squared distance (the same sum as ((xy - p) ** 2).sum(-1))
        keep = dx <= radius * radius
        d2 = dx
        return idx[keep], d2[keep]

    def near(self, position: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the samples within `radius` m of `position` (world)."""
        return self.near_d2(position, radius)[0]


@dataclass
class _Frame:
    """World state at one policy step."""

    ego: np.ndarray  # [x m, y m, heading rad, vx m/s, vy m/s]
    ego_features: np.ndarray  # [speed, yaw rate, acceleration, lateral offset] (ego-frame signs)
    ids: np.ndarray  # [N] int64 stable vehicle ids
    states: np.ndarray  # [N, 5] x, y, heading, vx, vy (world)
    sizes: np.ndarray  # [N, 2] length, width [m]
    obstacles: np.ndarray  # [O, 5] static objects, same layout as states
    obstacle_sizes: np.ndarray  # [O, 2]
    row_of: dict[int, int]
    # footprints as flat parts (vehicles [N * F], then the static obstacles [O * F] if any), concatenated by `_bev`
    footprint_x: tuple[np.ndarray, ...]  # world x of points covering each vehicle's / obstacle's box (m)
    footprint_y: tuple[np.ndarray, ...]  # world y of the same points (m)
    footprint_velocity: tuple[np.ndarray, ...]  # [N, 2] / [O, 2] world velocity of each footprint's owner (m/s)
    id_list: list[int] | None = None  # `ids` as a list (the next frame reuses ids, sizes, row_of if unchanged)
    foot_local: tuple[np.ndarray, np.ndarray] | None = None  # vehicle-frame footprint x, y [N, F] (m), from sizes
    n_boxes: int = 0  # N + O


def _vehicle_states(objects: list[Any], sizes: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    if not objects:
        return np.zeros((0, 5)), np.zeros((0, 2))
    states = np.array(
        [
            (o.position[0], o.position[1], o.heading, o.speed * math.cos(o.heading), o.speed * math.sin(o.heading))
            for o in objects
        ],
        dtype=np.float64,
    )
    if not sizes:
        return states, None
    return states, np.array([(o.LENGTH, o.WIDTH) for o in objects], dtype=np.float64)


def _connecting_lane(network: Any, index: tuple, _from: str, _to: str) -> int:
    """The lane of road (_from, _to) whose start is nearest the end of lane `index` (as highway-env's next_lane)."""
    lane = network.get_lane(index)
    end = lane.position(lane.length, 0.0)
    starts = [next_lane.position(0.0, 0.0) for next_lane in network.graph[_from][_to]]
    return int(np.argmin([float(np.sum((np.asarray(p) - end) ** 2)) for p in starts]))


class ObservationBuilder:
    """Builds the structured observation of one highway-env env; call `reset(env)` then `build(env)`."""

    # Footprint template in units of (length, width): 1 m x 0.5 m spacing for a 5 m x 2 m car (cells: 2 m x 1 m).
    _FOOT_U = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 6), np.linspace(-0.5, 0.5, 5), indexing="ij"), -1).reshape(-1, 2)
    _FOOT_UX, _FOOT_UY = np.ascontiguousarray(_FOOT_U[:, 0]), np.ascontiguousarray(_FOOT_U[:, 1])

    def __init__(self, config: ObservationConfig | None = None) -> None:
        self.config = config or ObservationConfig()
        c = self.config
        self.cell_x = (c.bev_x_range[1] - c.bev_x_range[0]) / c.bev_rows  # [m] per row
        self.cell_y = (c.bev_y_range[0] - c.bev_y_range[1]) / c.bev_cols  # [m] per col
        self.map_offsets = c.map_start + c.map_spacing * np.arange(c.map_points)  # [P] m
        self.ref_distances = c.ref_spacing * (1 + np.arange(c.ref_points))  # [R] m
        self._frame_base = np.arange(c.history, dtype=np.int64) * (BEV_CHANNELS * c.bev_rows * c.bev_cols)
        self.lanes: LaneCache | None = None
        self.frames: deque[_Frame] = deque(maxlen=c.history)
        self._ids: dict[int, int] = {}
        self._alive: list[Any] = []
        self._dt = 1.0  # [s] policy period
        self._route: list[tuple] = []
        self.command = COMMAND_FOLLOW
        self._objects = None
        self._objects_alive = ()
        self._aranges = np.arange(0, dtype=np.int64)
        self._local: tuple[Any, Any] = (None, None)  # (ego lane, its local coordinates) of the last snapshot

    # ------------------------------------------------------------------ episode bookkeeping
    def reset(self, env: Any) -> dict[str, np.ndarray]:
        """Cache the (static) lanes of the new episode's road and return the first observation."""
        self.lanes = LaneCache(env.road.network, self.config.lane_sample_spacing, self.config.tile_size)
        self.frames.clear()
        self._objects: tuple | None = None
        self._objects_alive: tuple = ()
        self._ids = {}
        self._alive = []
        self._dt = 1.0 / float(env.config["policy_frequency"])
        self._route = self._initial_route(env)
        self.command = self._route_command(env)
        frame = self._snapshot(env, previous=None)
        for _ in range(self.config.history):
            self.frames.append(frame)
        return self._observe(env)

    def build(self, env: Any) -> dict[str, np.ndarray]:
        """Record the current world state and return the observation (call once per policy step)."""
        if self.lanes is None:
            raise RuntimeError("ObservationBuilder.build called before reset")
        self.frames.append(self._snapshot(env, previous=self.frames[-1]))
        return self._observe(env)

    @property
    def route(self) -> list[tuple]:
        """The ego's planned route at reset: lane indices (from, to, id), current lane first."""
        return list(self._route)

    def _vehicle_id(self, vehicle: Any) -> int:
        key = id(vehicle)
        if key not in self._ids:
            self._ids[key] = len(self._ids)
            # keep the object alive so that its id() cannot be reused by a new vehicle this episode
            self._alive.append(vehicle)
        return self._ids[key]

    def _snapshot(self, env: Any, previous: _Frame | None) -> _Frame:
        ego = env.vehicle
        heading = float(ego.heading)
        speed = float(ego.speed)
        ego_state = np.array([ego.position[0], ego.position[1], heading, speed * math.cos(heading), speed * math.sin(heading)])
        if previous is None:
            yaw_rate, accel = 0.0, 0.0
        else:
            yaw_rate = -(((heading - float(previous.ego[2])) + math.pi) % (2 * math.pi) - math.pi) / self._dt  # + = left
            accel = (speed - float(previous.ego_features[0])) / self._dt
        local = ego.lane.local_coordinates(ego.position)
        self._local = (ego.lane, local)  # (reused by _ref_points when the target lane is this lane)
        lateral = -float(local[1])  # highway-env's r is positive to the right
        ego_features = np.array(
            [
                _clamp(speed, SPEED_CLIP),
                _clamp(yaw_rate, YAW_RATE_CLIP),
                _clamp(accel, ACCEL_CLIP),
                _clamp(lateral, LATERAL_OFFSET_CLIP),
            ]
        )
        others = [v for v in env.road.vehicles if v is not ego]
        id_list = [self._vehicle_id(v) for v in others]
        if previous is not None and previous.id_list == id_list and id_list:
            # the same vehicles as the last frame: their ids, sizes and footprint template are unchanged
            states = _vehicle_states(others, sizes=False)[0]
            ids, sizes, row_of, foot_local = previous.ids, previous.sizes, previous.row_of, previous.foot_local
        else:
            states, sizes = _vehicle_states(others)
            ids = np.array(id_list, dtype=np.int64)
            row_of = dict(zip(id_list, range(len(id_list))))
            foot_local = self._foot_local(sizes)
        footprint_x, footprint_y = self._footprints(states, sizes, foot_local)
        # static objects never move (highway-env steps vehicles only): their states and footprints are cached
        solid = tuple(o for o in env.road.objects if getattr(o, "solid", True))
        if solid:
            key = tuple(map(id, solid))
            if self._objects is None or self._objects[0] != key:
                self._objects_alive = solid  # keep them alive: their id() identifies them
                o_states, o_sizes = _vehicle_states(list(solid))
                o_x, o_y = self._footprints(o_states, o_sizes)
                self._objects = (key, o_states, o_sizes, o_x.ravel(), o_y.ravel(), o_states[:, 3:5])
            _, obstacles, obstacle_sizes, o_x, o_y, o_v = self._objects
            footprint_x = (footprint_x.ravel(), o_x)
            footprint_y = (footprint_y.ravel(), o_y)
            velocity = (states[:, 3:5], o_v)
        else:
            obstacles, obstacle_sizes = np.zeros((0, 5)), np.zeros((0, 2))
            footprint_x, footprint_y, velocity = (footprint_x.ravel(),), (footprint_y.ravel(),), (states[:, 3:5],)
        return _Frame(
            ego=ego_state,
            ego_features=ego_features,
            ids=ids,
            states=states,
            sizes=sizes,
            obstacles=obstacles,
            obstacle_sizes=obstacle_sizes,
            row_of=row_of,
            footprint_x=footprint_x,
            footprint_y=footprint_y,
            footprint_velocity=velocity,
            id_list=id_list,
            foot_local=foot_local,
            n_boxes=len(states) + len(obstacles),
        )

    def _foot_local(self, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vehicle-frame x, y [n, F] (m) of the footprint points of boxes of sizes [n, 2] (m)."""
        return sizes[:, 0:1] * self._FOOT_UX, sizes[:, 1:2] * self._FOOT_UY

    def _footprints(
        self, boxes: np.ndarray, sizes: np.ndarray, local: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World x, y [n, F] of the footprint points of boxes [n, >=3] (x, y, heading) of sizes [n, 2] (m)."""
        lx, ly = self._foot_local(sizes) if local is None else local  # [n, F] vehicle frame (m)
        ch, sh = np.cos(boxes[:, 2:3]), np.sin(boxes[:, 2:3])
        return boxes[:, 0:1] + lx * ch - ly * sh, boxes[:, 1:2] + lx * sh + ly * ch

    # ------------------------------------------------------------------ the observation
    def _observe(self, env: Any) -> dict[str, np.ndarray]:
        c = self.config
        now = self.frames[-1]
        frame = EgoFrame(now.ego[0], now.ego[1], now.ego[2])
        out: dict[str, np.ndarray] = {}
        out["ego"] = self._ego(frame)
        agents, agents_world, agent_ids = self._agents(frame)
        out["agents"], out["agents_world"], out["agent_ids"] = agents, agents_world, agent_ids
        near, near_d2 = self.lanes.near_d2(frame.origin, c.map_radius)
        out["bev"] = self._bev(frame, near)
        out["map"] = self._map(frame, near, near_d2)
        command = np.zeros(N_COMMANDS, dtype=np.float32)
        command[self.command] = 1.0
        out["nav"] = {"command": command, "ref_points": self._ref_points(env, frame)}
        out["ego_world"] = np.array([now.ego[0], now.ego[1], (now.ego[2] + np.pi) % (2 * np.pi) - np.pi], dtype=np.float32)
        return out

    def _ego(self, frame: EgoFrame) -> np.ndarray:
        rows = []
        two_pi, pi, heading = 2 * np.pi, np.pi, frame.heading
        for f in self.frames:
            rel = -(((float(f.ego[2]) - heading) + pi) % two_pi - pi)
            speed, yaw_rate, accel, lateral = f.ego_features
            rows.append((speed, math.cos(rel), math.sin(rel), yaw_rate, accel, lateral))
        return np.asarray(rows, dtype=np.float32)

    def _agents(self, frame: EgoFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.config
        K, T = c.agents_count, c.history
        agents = np.zeros((K, T, AGENT_FEATURES), dtype=np.float32)
        agents_world = np.zeros((K, 3), dtype=np.float32)
        agent_ids = np.full(K, -1, dtype=np.int64)
        now = self.frames[-1]
        if len(now.ids) == 0:
            return agents, agents_world, agent_ids
        d = now.states[:, :2] - frame.origin
        d2 = (d * d).sum(-1).tolist()
        # a stable sort by squared distance (as np.argsort(kind="stable"); python's sort is cheaper on a few values)
        order = sorted(range(len(d2)), key=d2.__getitem__)[:K]
        slot_ids = now.ids[order]
        n = len(slot_ids)
        agent_ids[:n] = slot_ids
        chosen = now.states[order]
        agents_world[:n, :2] = chosen[:, :2]
        agents_world[:n, 2] = wrap_to_pi(chosen[:, 2])
        # all frames at once: rows of the slot vehicles in every frame (python dict look-ups, K x T of them)
        cells, rows, base = [], [], 0  # cells: flat (slot, time) index k * T + t
        keys = slot_ids.tolist()
        for t, f in enumerate(self.frames):
            row_of = f.row_of
            for k, vid in enumerate(keys):
                r = row_of.get(vid)
                if r is not None:
                    cells.append(k * T + t)
                    rows.append(base + r)
            base += len(f.ids)
        states = np.concatenate([f.states for f in self.frames])[rows]  # [n_hit, 5]
        feats = np.empty((len(rows), AGENT_FEATURES))
        feats[:, 0] = 1.0
        feats[:, 1:3] = _clip(frame.points(states[:, :2]), POSITION_CLIP)
        feats[:, 3:5] = _clip(frame.vectors(states[:, 3:5]), VELOCITY_CLIP)
        rel = frame.headings(states[:, 2])
        np.cos(rel, out=feats[:, 5])
        np.sin(rel, out=feats[:, 6])
        agents.reshape(K * T, AGENT_FEATURES)[cells] = feats
        return agents, agents_world, agent_ids

    def _cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ego-frame x, y [n] -> (flat cell index row * W + col, inside) of the BEV grid."""
        c = self.config
        row = x - c.bev_x_range[0]
        row *= 1.0 / self.cell_x
        row = np.floor(row, out=row).astype(np.int64)
        col = c.bev_y_range[0] - y
        if self.cell_y != 1.0:  # (x * 1.0 is x: skip the no-op multiply of the default 1 m columns)
            col *= 1.0 / self.cell_y
        col = np.floor(col, out=col).astype(np.int64)
        # negative cells become huge unsigned numbers: one comparison per axis
        inside = (row.view(np.uint64) < c.bev_rows) & (col.view(np.uint64) < c.bev_cols)
        row *= c.bev_cols
        row += col
        return row, inside

    def _bev(self, frame: EgoFrame, near: np.ndarray) -> np.ndarray:
        c = self.config
        T, H, W = c.history, c.bev_rows, c.bev_cols
        bev = np.zeros((T, BEV_CHANNELS, H, W), dtype=np.float32)
        frames = self.frames
        # Channel 3, drivable area: the cached stamps across each nearby lane sample (lanes are static, so every
        # frame drawn in the current ego frame has the same drivable area). Channels 0-2: footprints (cached per
        # frame in world coordinates) of all frames. Both point sets go through one transform and one cell pass.
        parts_x, parts_y = [], []
        n_stamps = 0
        if len(near):
            # only the samples whose stamps can reach the window (half a lane width + 1 m margin)
            lanes = self.lanes
            # (a superset is harmless: stamps outside the grid are dropped by `_cells`; one margin for all lanes)
            cx, cy = frame.xy(lanes.x[near], lanes.y[near])
            margin = lanes.max_margin
            in_window = (
                (cx >= c.bev_x_range[0] - margin) & (cx <= c.bev_x_range[1] + margin)
                & (cy <= c.bev_y_range[0] + margin) & (cy >= c.bev_y_range[1] - margin)
            )
            chosen = near[in_window]
            parts_x.append(lanes.stamp_x[chosen].ravel())
            parts_y.append(lanes.stamp_y[chosen].ravel())
            n_stamps = len(chosen) * STAMPS_ACROSS
        counts = [f.n_boxes for f in frames]
        n_boxes = sum(counts)
        if n_boxes:
            for f in frames:
                parts_x.extend(f.footprint_x)
                parts_y.extend(f.footprint_y)
        if not parts_x:
            return bev
        cell, inside = self._cells(*frame.xy(np.concatenate(parts_x), np.concatenate(parts_y)))
        if n_stamps:
            drivable = np.zeros(H * W, dtype=np.float32)
            stamp_cell = cell[:n_stamps]
            drivable[stamp_cell[inside[:n_stamps]]] = 1.0
            bev[:, 3] = drivable.reshape(H, W)
        if not n_boxes:
            return bev
        velocity = np.concatenate([part for f in frames for part in f.footprint_velocity])  # [n, 2]
        n_foot = len(self._FOOT_UX)
        rel_v = _clip(frame.vectors(velocity - frames[-1].ego[3:5]) * (1.0 / c.bev_velocity_scale), 1.0)
        hit = np.flatnonzero(inside[n_stamps:])
        owner = hit // n_foot  # the box of each footprint point inside the grid
        flat = cell[n_stamps:][hit]
        flat += np.repeat(self._frame_base[: len(counts)], counts)[owner]  # channel 0 of the box's frame
        rel_v = rel_v[owner].T
        out = bev.reshape(-1)
        out[flat] = 1.0
        flat += H * W
        out[flat] = rel_v[0]
        flat += H * W
        out[flat] = rel_v[1]
        return bev

    def _map(self, frame: EgoFrame, near: np.ndarray, near_d2: np.ndarray) -> np.ndarray:
        """`near`: sample indices within the map radius, `near_d2`: their squared distances to the ego [m²]."""
        c = self.config
        out = np.zeros((c.map_lanes, c.map_points, MAP_FEATURES), dtype=np.float32)
        n = len(near)
        if not n:
            return out
        lanes = self.lanes
        order = near[np.argsort(near_d2, kind="stable")]
        # per lane, the rank (in `order`) of its nearest sample; n where the lane has none nearby
        first = np.full(len(lanes.lanes), n, dtype=np.int64)
        np.minimum.at(first, lanes.lane_of[order], self._arange(n))
        lane = np.argsort(first, kind="stable")[: c.map_lanes]
        lane = lane[first[lane] < n]  # [m] nearest lanes, nearest first
        sample = order[first[lane]]  # [m] each lane's sample nearest to the ego
        m = len(lane)
        s = lanes.s[sample][:, None] + self.map_offsets  # [m, P] m along each lane
        valid = (s >= -1e-6) & (s <= lanes.length_hi[lane][:, None])
        k = np.rint(s / lanes.spacing).astype(np.int64)
        np.minimum(k, (lanes.n_samples[lane] - 1)[:, None], out=k)
        np.maximum(k, 0, out=k)
        k += lanes.offsets[lane][:, None]
        rel = frame.headings(lanes.heading[k])
        feats = np.empty((m, c.map_points, MAP_FEATURES))
        feats[..., 0] = 1.0
        px, py = frame.xy(lanes.x[k], lanes.y[k])  # [m, P] each
        feats[..., 1] = _clip(px, POSITION_CLIP)
        feats[..., 2] = _clip(py, POSITION_CLIP)
        feats[..., 3] = np.cos(rel)
        feats[..., 4] = np.sin(rel)
        feats *= valid[..., None]
        out[:m] = feats
        return out

    def _arange(self, n: int) -> np.ndarray:
        if len(self._aranges) < n:
            self._aranges = np.arange(max(n, 2 * len(self._aranges)), dtype=np.int64)
        return self._aranges[:n]

    # ------------------------------------------------------------------ navigation
    def _initial_route(self, env: Any) -> list[tuple]:
        ego = env.vehicle
        network = env.road.network
        route = [tuple(ego.lane_index)]
        for index in getattr(ego, "route", None) or []:
            if tuple(index[:2]) == route[-1][:2]:
                continue
            lane_id = index[2]
            if lane_id is None:
                lane_id = _connecting_lane(network, route[-1], index[0], index[1])
            route.append((index[0], index[1], lane_id))
        return route

    def _route_command(self, env: Any) -> int:
        if len(self._route) < 2:
            return COMMAND_FOLLOW
        network = env.road.network
        first, last = network.get_lane(self._route[0]), network.get_lane(self._route[-1])
        # highway-env headings increase clockwise on screen; ego frame left = positive.
        change = -float(wrap_to_pi(last.heading_at(last.length) - first.heading_at(0.0)))
        if change > math.pi / 4:
            return COMMAND_LEFT
        if change < -math.pi / 4:
            return COMMAND_RIGHT
        return COMMAND_STRAIGHT

    def _next_lane(self, network: Any, index: tuple) -> tuple | None:
        """The lane after `index`: the route's next segment, else a deterministic successor."""
        for a, b in zip(self._route[:-1], self._route[1:]):
            if a[:2] == index[:2]:
                return (b[0], b[1], _connecting_lane(network, index, b[0], b[1]))
        successors = network.graph.get(index[1], {})
        if not successors:
            return None
        _to = sorted(successors)[0]
        return (index[1], _to, _connecting_lane(network, index, index[1], _to))

    def _ref_points(self, env: Any, frame: EgoFrame) -> np.ndarray:
        c = self.config
        out = np.zeros((c.ref_points, REF_FEATURES), dtype=np.float32)
        ego = env.vehicle
        network = env.road.network
        index = tuple(getattr(ego, "target_lane_index", None) or ego.lane_index)
        lane = network.get_lane(index)
        cached_lane, local = self._local
        if lane is not cached_lane:
            local = lane.local_coordinates(ego.position)
        s = float(local[0])
        targets = s + self.ref_distances
        if type(lane) is _straight_lane() and targets[-1] <= lane.length:
            # all on the current straight lane (the common case): StraightLane.position, vectorised
            out[:, 0] = 1.0
            wx, wy = frame.xy(lane.start[0] + targets * lane.direction[0], lane.start[1] + targets * lane.direction[1])
            out[:, 1] = _clip(wx, POSITION_CLIP)
            out[:, 2] = _clip(wy, POSITION_CLIP)
            return out
        world = []
        for distance in self.ref_distances:
            target = s + distance
            while lane is not None and target > lane.length:
                target -= lane.length
                index = self._next_lane(network, index)
                lane = network.get_lane(index) if index is not None else None
            if lane is None:
                break
            world.append(lane.position(target, 0.0))
            # keep walking from this lane for the next reference point
            s = target - distance
        if world:
            n = len(world)
            out[:n, 0] = 1.0
            out[:n, 1:] = _clip(frame.points(np.asarray(world, dtype=np.float64)), POSITION_CLIP)
        return out

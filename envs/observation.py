"""The structured observation (docs/CONTRACTS.md, "Observation"), built from highway-env's road state.

Everything is expressed in the *current ego frame*: origin at the ego's centre, x forward, y to the
driver's left, metres. highway-env's world frame draws y downwards (lane 0 is the leftmost lane and
has the smallest y), so the driver's left is the world's clockwise side; the ego frame here is the
mirror image that makes "y left" true on screen. Relative headings follow the same convention:
positive = pointing to the ego's left.

Cost: lane centre-lines are static within an episode, so they are sampled once per reset (world frame,
every `lane_sample_spacing` m) and bucketed into square tiles; each step only gathers the block of tiles
around the ego's tile (cached per tile) and transforms/rasterises with numpy. `ObservationBuilder.build` is
the only per-step entry point. Per step the cost is mostly numpy's per-call overhead (a few hundred points
at most besides the BEV's), so the code favours few numpy calls over fewer element operations: python
floats for the few-value parts (ego rows, reference points, agent distances), stacked coordinates, in-place
operations, `take` / `compress` rather than fancy / boolean indexing. Every change to these computations
must keep the outputs bit-identical (the same floating-point operations in the same order per value).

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

import bisect
import functools
import math
from collections import OrderedDict, deque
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
        self.heading = float(heading)
        self.cos, self.sin = c, s = math.cos(heading), math.sin(heading)
        # origin and the row-vector form of x_e = dx cos + dy sin, y_e = dx sin - dy cos (a rotation and a
        # mirror: y left), from one array
        pose = np.array([[x, y], [c, s], [s, -c]], dtype=np.float64)
        self.origin, self._rotation = pose[0], pose[1:]
        self._offset = self.origin @ self._rotation
        self.offset: tuple[float, float] = tuple(self._offset.tolist())  # (python floats)

    def points(self, xy: np.ndarray) -> np.ndarray:
        """[..., 2] world positions [m] -> [..., 2] ego-frame positions [m]."""
        return xy @ self._rotation - self._offset

    def xy(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World x, y arrays [m] -> ego-frame x, y arrays (as `points`, on separate contiguous coordinates:
        numpy's broadcasting over a trailing axis of 2 is several times slower)."""
        return x * self.cos + y * self.sin - self._offset[0], x * self.sin - y * self.cos - self._offset[1]

    def xy_stacked(self, xy: np.ndarray, out: np.ndarray) -> np.ndarray:
        """World x, y stacked on the first axis [2, ...] -> ego-frame x, y into `out` [2, ...]: the operations of
        `xy` (x cos + y sin - o_x and x sin + y (-cos) - o_y, which is x sin - y cos - o_y exactly) in three
        numpy calls (cheaper on small arrays; on large ones `xy` is faster)."""
        ones = (1,) * (xy.ndim - 1)
        prod = xy[None] * self._rotation.reshape(2, 2, *ones)  # [out coord, in coord, ...]
        np.add(prod[:, 0], prod[:, 1], out=out)
        out -= self._offset.reshape(2, *ones)
        return out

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
        return np.negative(rel, out=rel)  # (not pi - rel: that is +0 where -(rel - pi) is -0)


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


class _Block:
    """The lane samples of a block of tiles, in tile order then sample index order, and their lane runs.

    Runs: stretches of consecutive block samples on one lane (a lane crossing several tiles has several runs).
    Runs are disjoint intervals of block positions, so comparing two runs' positions compares the positions of
    every sample in them: `_map` picks lanes from per-run minima with the same tie-breaking as a stable sort.
    """

    __slots__ = ("idx", "x", "y", "s", "stamp_x", "stamp_y", "run_starts", "run_bounds", "run_lane")

    # (For the common single-span block the arrays are views of the lane cache's tile-sorted arrays.)

    def __init__(
        self, idx: np.ndarray, x: np.ndarray, y: np.ndarray, s: np.ndarray, stamp_x: np.ndarray,
        stamp_y: np.ndarray, runs: list[int], run_lane: list[int],
    ) -> None:
        self.idx, self.x, self.y, self.s = idx, x, y, s  # [B] sample indices, world x, y [m], s along the lane [m]
        self.stamp_x, self.stamp_y = stamp_x, stamp_y  # [B, A] world x, y of their drivable-area stamps [m]
        self.run_starts = np.array(runs, dtype=np.int64)  # [R] block position of each run's first sample
        self.run_bounds = list(zip(runs, runs[1:] + [len(idx)]))  # [R] (start, end) block positions
        self.run_lane = run_lane  # [R] lane of each run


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
        # the same as contiguous per-coordinate arrays (per-step transforms run on these) [N] m
        self.x, self.y = np.ascontiguousarray(self.xy[:, 0]), np.ascontiguousarray(self.xy[:, 1])
        # how far a sample's stamps reach from its centre, + 1 m margin (BEV window pre-filter) [N] m
        self.margin = 0.5 * self.widths[self.lane_of] + 1.0
        self.max_margin = float(self.margin.max()) if len(self.margin) else 1.0
        self.n_samples = np.diff(self.offsets)  # [L]
        self.length_hi = self.lengths + 1e-6  # [L] m, last valid s of each lane (map points)
        # per lane: (last valid s [m] of its map points, index of its last sample, index of its first sample),
        # as one float64 table [L, 3] so that `_map` gathers the selected lanes' rows at once (exact integers)
        self.lane_table = np.stack((self.length_hi, self.n_samples - 1.0, self.offsets[:-1]), axis=-1)
        # x, y, heading of every sample [3, N] (one gather for the map points)
        self.xyh = np.stack((self.x, self.y, self.heading))
        tiles = np.floor(self.xy / tile_size).astype(np.int64)
        keys = tiles[:, 0] * 1_000_003 + tiles[:, 1]
        self._order = np.argsort(keys, kind="stable")
        sorted_keys = keys[self._order]
        unique, starts = np.unique(sorted_keys, return_index=True)
        ends = np.append(starts[1:], len(sorted_keys))
        # Tiles sorted by key = (ix, iy) lexicographically, their samples contiguous in `_order`: the tiles
        # ix, y0..y1 of one tile column are one contiguous span of the sorted samples (found by bisection).
        self._tile_keys: list[int] = unique.tolist()
        self._tile_starts: list[int] = starts.tolist()
        self._tile_ends: list[int] = ends.tolist()
        # per-sample arrays in that order: a block of tiles is a few contiguous spans of them (sequential reads)
        self._sorted_x, self._sorted_y, self._sorted_s = self.x[self._order], self.y[self._order], self.s[self._order]
        # Drivable-area stamps of the sorted samples: points across the lane every ~0.5 m (a 4 m lane: 9
        # points), world x and y [N, A] m each.
        order = self._order
        across = self.widths[self.lane_of[order]][:, None] * np.linspace(-0.5, 0.5, STAMPS_ACROSS)[None, :]
        normal = self.normal[order]
        self._sorted_stamp_x = self._sorted_x[:, None] + across * normal[:, 0:1]
        self._sorted_stamp_y = self._sorted_y[:, None] + across * normal[:, 1:2]
        # runs of the sorted samples: position of every lane change (or tile change: tiles are sorted by
        # sample index, hence by lane, within themselves), and the lane of each run
        sorted_lane = self.lane_of[self._order]
        run_starts = np.flatnonzero(sorted_lane[1:] != sorted_lane[:-1]) + 1
        self._run_starts: list[int] = [0] + run_starts.tolist()
        self._run_lane: list[int] = sorted_lane[self._run_starts].tolist() if len(sorted_lane) else []
        # tile block (x0, x1, y0, y1) -> _Block (see `nearby`: the ego keeps a block while it stays in a tile)
        self._blocks: dict[tuple[int, int, int, int], _Block] = {}

    def _block(self, key: tuple[int, int, int, int]) -> _Block:
        block = self._blocks.get(key)
        if block is None:
            x0, x1, y0, y1 = key
            keys, run_starts = self._tile_keys, self._run_starts
            spans: list[list[int]] = []  # [start, end) in the sorted samples, one per tile column (merged if adjacent)
            for ix in range(x0, x1 + 1):
                lo = bisect.bisect_left(keys, ix * 1_000_003 + y0)
                hi = bisect.bisect_right(keys, ix * 1_000_003 + y1)
                if lo < hi:
                    a, b = self._tile_starts[lo], self._tile_ends[hi - 1]
                    if spans and spans[-1][1] == a:
                        spans[-1][1] = b
                    else:
                        spans.append([a, b])
            # the sorted samples' runs clipped to each span, in block positions
            runs: list[int] = []
            run_lane: list[int] = []
            n = 0
            for a, b in spans:
                first = bisect.bisect_right(run_starts, a) - 1  # the run holding sample a
                last = bisect.bisect_left(run_starts, b)  # runs first..last-1 meet [a, b)
                runs.append(n)
                runs.extend(r - a + n for r in run_starts[first + 1 : last])
                run_lane.extend(self._run_lane[first:last])
                n += b - a
            if len(spans) == 1:  # (the common case: views)
                (a, b), = spans
                arrays = tuple(v[a:b] for v in self._sorted_arrays())
            else:
                arrays = tuple(
                    np.concatenate([v[a:b] for a, b in spans]) if spans else v[:0]
                    for v in self._sorted_arrays()
                )
            block = self._blocks[key] = _Block(*arrays, runs, run_lane)
        return block

    def _sorted_arrays(self) -> tuple[np.ndarray, ...]:
        return (self._order, self._sorted_x, self._sorted_y, self._sorted_s, self._sorted_stamp_x,
                self._sorted_stamp_y)

    def nearby(self, position: np.ndarray, radius: float) -> tuple[_Block, np.ndarray, np.ndarray, np.ndarray]:
        """The tile block around `position` (world), its samples' offsets dx, dy [B] (m, world axes) from it and
        their squared distances [B] (m²) to it; the samples within `radius` m are those with d2 <= radius²."""
        t = self.tile_size
        px, py = float(position[0]), float(position[1])
        # The tiles within n = ceil(radius / t) tiles of the position's tile hold every sample within `radius`;
        # keyed by the position's tile, the block changes only when the position changes tile. (A block is a
        # superset of the samples within the radius, in tile order: the builder's results are the same for any.)
        n = math.ceil(radius / t)
        kx, ky = math.floor(px / t), math.floor(py / t)
        block = self._block((kx - n, kx + n, ky - n, ky + n))
        dx = block.x - px
        dy = block.y - py
        d2 = dx * dx
        d2 += dy * dy  # squared distance (the same sum as ((xy - p) ** 2).sum(-1))
        return block, dx, dy, d2

    def near_d2(self, position: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the samples within `radius` m of `position` (world), and their squared distances [m²]."""
        block, _, _, d2 = self.nearby(position, radius)
        keep = d2 <= radius * radius
        return block.idx[keep], d2[keep]

    def near(self, position: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the samples within `radius` m of `position` (world)."""
        return self.near_d2(position, radius)[0]


def _lane_geometry(lane: Any) -> tuple | None:
    """Everything `LaneCache` reads from `lane` (centre-line, width, length) as a hashable key, or None for
    a lane type whose geometry is not keyed here (its cache is then never shared)."""
    from highway_env.road.lane import CircularLane, SineLane, StraightLane

    kind = type(lane)
    if kind is StraightLane:
        return ("straight", *map(float, lane.start), *map(float, lane.end), float(lane.width))
    if kind is SineLane:
        return ("sine", *map(float, lane.start), *map(float, lane.end), float(lane.width),
                float(lane.amplitude), float(lane.pulsation), float(lane.phase))
    if kind is CircularLane:
        return ("circular", *map(float, lane.center), float(lane.radius), float(lane.start_phase),
                float(lane.end_phase), float(lane.direction), float(lane.width))
    return None


_SHARED_LANE_CACHES: "OrderedDict[tuple, LaneCache]" = OrderedDict()
SHARED_LANE_CACHES_MAX = 8  # road geometries kept per process (least recently used dropped first)


def lane_cache_for(network: Any, spacing: float, tile_size: float) -> LaneCache:
    """The `LaneCache` of `network`, shared by every road of the same geometry in this process.

    highway-env builds a new but identical road at every reset, and sampling it is the dominant cost of a
    reset (a 4-lane highway: ~6 ms, more than a policy step costs); envs of one process (a SerialEnv worker)
    share it too. The key is every lane's graph position and exact geometry, so two roads share a cache only
    if `LaneCache` would compute the same arrays for both; a lane type without a geometry key disables sharing.
    A cache is read-only after construction apart from its block memo, itself a function of the geometry.
    """
    parts = []
    for _from, tos in network.graph.items():
        for _to, lanes in tos.items():
            for lane_id, lane in enumerate(lanes):
                geometry = _lane_geometry(lane)
                if geometry is None:
                    return LaneCache(network, spacing, tile_size)
                parts.append((_from, _to, lane_id, geometry))
    key = (float(spacing), float(tile_size), tuple(parts))
    cache = _SHARED_LANE_CACHES.get(key)
    if cache is None:
        cache = _SHARED_LANE_CACHES[key] = LaneCache(network, spacing, tile_size)
        while len(_SHARED_LANE_CACHES) > SHARED_LANE_CACHES_MAX:
            _SHARED_LANE_CACHES.popitem(last=False)
    else:
        _SHARED_LANE_CACHES.move_to_end(key)
    return cache


@dataclass
class _Frame:
    """World state at one policy step."""

    ego: tuple[float, float, float, float, float]  # x m, y m, heading rad, vx m/s, vy m/s
    ego_features: tuple[float, float, float, float]  # speed, yaw rate, acceleration, lateral offset (ego-frame signs)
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
    state_rows: list[tuple[float, ...]] | None = None  # `states` as python rows (agent distances, agents_world)


def _state_rows(objects: list[Any]) -> list[tuple[float, float, float, float, float]]:
    """(x, y, heading, vx, vy) of each object (world), python floats."""
    rows = []
    cos, sin = math.cos, math.sin
    for o in objects:
        x, y = o.position.tolist()
        heading, speed = o.heading, o.speed
        rows.append((x, y, float(heading), float(speed * cos(heading)), float(speed * sin(heading))))
    return rows


def _vehicle_states(objects: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """States [n, 5] (as `_state_rows`) and sizes [n, 2] (length, width, m) of objects."""
    if not objects:
        return np.zeros((0, 5)), np.zeros((0, 2))
    states = np.array(_state_rows(objects), dtype=np.float64)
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
        self._layouts: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}  # see `_footprint_layout`
        # padded grid cell (see `_cells`) -> grid cell row * W + col, -1 for the border cells
        grid = np.full((c.bev_rows + 2, c.bev_cols + 2), -1, dtype=np.int64)
        grid[: c.bev_rows, : c.bev_cols] = np.arange(c.bev_rows * c.bev_cols).reshape(c.bev_rows, c.bev_cols)
        self._grid_cell = grid.reshape(-1)
        # the BEV window in the ego frame: centre, half sizes and farthest corner distance (m)
        (x0, x1), (y0, y1) = c.bev_x_range, c.bev_y_range
        self._window_centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        self._window_half = (0.5 * abs(x1 - x0), 0.5 * abs(y0 - y1))
        self._window_reach = math.hypot(max(abs(x0), abs(x1)), max(abs(y0), abs(y1)))
        self.lanes: LaneCache | None = None
        self.frames: deque[_Frame] = deque(maxlen=c.history)
        self._ids: dict[int, int] = {}
        self._alive: list[Any] = []
        self._dt = 1.0  # [s] policy period
        self._route: list[tuple] = []
        self.command = COMMAND_FOLLOW
        self._objects = None
        self._objects_alive = ()
        self._local: tuple[Any, Any] = (None, None)  # (ego lane, its local coordinates) of the last snapshot
        self._no_obstacles = (np.zeros((0, 5)), np.zeros((0, 2)))  # (obstacle states, sizes) of roads without any
        self._straights: dict[int, tuple[Any, tuple | None]] = {}  # see `_straight` (per episode)
        self._ref_distance_list: list[float] = self.ref_distances.tolist()
        # per agent feature 1..4 (x, y, vx, vy): the clip bound
        self._agent_bounds = np.array([POSITION_CLIP, POSITION_CLIP, VELOCITY_CLIP, VELOCITY_CLIP])

    # ------------------------------------------------------------------ episode bookkeeping
    def reset(self, env: Any) -> dict[str, np.ndarray]:
        """Cache the (static) lanes of the new episode's road and return the first observation."""
        self.lanes = lane_cache_for(env.road.network, self.config.lane_sample_spacing, self.config.tile_size)
        self.frames.clear()
        self._objects: tuple | None = None
        self._objects_alive: tuple = ()
        self._ids = {}
        self._alive = []
        self._straights = {}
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
        x, y = ego.position.tolist()
        ego_state = (x, y, heading, speed * math.cos(heading), speed * math.sin(heading))
        if previous is None:
            yaw_rate, accel = 0.0, 0.0
        else:
            yaw_rate = -(((heading - previous.ego[2]) + math.pi) % (2 * math.pi) - math.pi) / self._dt  # + = left
            accel = (speed - previous.ego_features[0]) / self._dt
        local = ego.lane.local_coordinates(ego.position)
        self._local = (ego.lane, local)  # (reused by _ref_points when the target lane is this lane)
        lateral = -float(local[1])  # highway-env's r is positive to the right
        ego_features = (
            _clamp(speed, SPEED_CLIP),
            _clamp(yaw_rate, YAW_RATE_CLIP),
            _clamp(accel, ACCEL_CLIP),
            _clamp(lateral, LATERAL_OFFSET_CLIP),
        )
        others = [v for v in env.road.vehicles if v is not ego]
        ids_of = self._ids
        id_list = [ids_of.get(id(v), -1) for v in others]
        if -1 in id_list:  # (new vehicles)
            id_list = [self._vehicle_id(v) for v in others]
        rows = _state_rows(others)  # (also kept as python floats: agent distances, agents_world)
        if previous is not None and previous.id_list == id_list and id_list:
            # the same vehicles as the last frame: their ids, sizes and footprint template are unchanged
            states = np.array(rows, dtype=np.float64)
            ids, sizes, row_of, foot_local = previous.ids, previous.sizes, previous.row_of, previous.foot_local
        else:
            states = np.array(rows, dtype=np.float64) if rows else np.zeros((0, 5))
            sizes = np.array([(o.LENGTH, o.WIDTH) for o in others], dtype=np.float64) if others else np.zeros((0, 2))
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
            obstacles, obstacle_sizes = self._no_obstacles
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
            n_boxes=len(rows) + len(obstacles),
            state_rows=rows,
        )

    def _foot_local(self, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vehicle-frame x, y [n, F] (m) of the footprint points of boxes of sizes [n, 2] (m)."""
        return sizes[:, 0:1] * self._FOOT_UX, sizes[:, 1:2] * self._FOOT_UY

    def _footprints(
        self, boxes: np.ndarray, sizes: np.ndarray, local: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World x, y [n, F] of the footprint points of boxes [n, >=3] (x, y, heading) of sizes [n, 2] (m)."""
        lx, ly = self._foot_local(sizes) if local is None else local  # [n, F] vehicle frame (m)
        # x = (bx + lx cos h) - ly sin h and y = (by + lx sin h) + ly cos h, both at once: [2, n, F]
        cs = np.empty((2, len(boxes), 1))
        np.cos(boxes[:, 2:3], cs[0])
        np.sin(boxes[:, 2:3], cs[1])
        xy = lx * cs  # [lx cos h, lx sin h]
        xy += boxes[:, None, 0:2].transpose(2, 0, 1)  # + [bx, by]
        ly_cs = ly * cs  # [ly cos h, ly sin h]
        xy[0] -= ly_cs[1]
        xy[1] += ly_cs[0]
        return xy[0], xy[1]

    # ------------------------------------------------------------------ the observation
    def _observe(self, env: Any) -> dict[str, np.ndarray]:
        c = self.config
        now = self.frames[-1]
        x, y, heading = now.ego[0], now.ego[1], now.ego[2]
        frame = EgoFrame(x, y, heading)
        out: dict[str, np.ndarray] = {}
        out["ego"] = self._ego(frame)
        agents, agents_world, agent_ids = self._agents(frame)
        out["agents"], out["agents_world"], out["agent_ids"] = agents, agents_world, agent_ids
        block, dx, dy, d2 = self.lanes.nearby((x, y), c.map_radius)
        out["bev"] = self._bev(frame, block, dx, dy, d2)
        out["map"] = self._map(frame, block, d2)
        command = np.array([float(i == self.command) for i in range(N_COMMANDS)], dtype=np.float32)
        out["nav"] = {"command": command, "ref_points": self._ref_points(env, frame)}
        out["ego_world"] = np.array([x, y, (heading + math.pi) % (2 * math.pi) - math.pi], dtype=np.float32)
        return out

    def _ego(self, frame: EgoFrame) -> np.ndarray:
        rows = []
        two_pi, pi, heading = 2 * math.pi, math.pi, frame.heading
        for f in self.frames:
            rel = -(((f.ego[2] - heading) + pi) % two_pi - pi)
            speed, yaw_rate, accel, lateral = f.ego_features
            rows.append((speed, math.cos(rel), math.sin(rel), yaw_rate, accel, lateral))
        return np.array(rows, dtype=np.float32)

    def _agents(self, frame: EgoFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.config
        K, T = c.agents_count, c.history
        agents = np.zeros((K, T, AGENT_FEATURES), dtype=np.float32)
        agents_world = np.zeros((K, 3), dtype=np.float32)
        now = self.frames[-1]
        state_rows = now.state_rows
        if not state_rows:
            return agents, agents_world, np.array([-1] * K, dtype=np.int64)
        # squared distances to the ego in python floats (the same operations as ((states[:, :2] - origin)²).sum(-1))
        ox, oy = now.ego[0], now.ego[1]
        d2 = []
        for r in state_rows:
            dx, dy = r[0] - ox, r[1] - oy
            d2.append(dx * dx + dy * dy)
        # a stable sort by squared distance (as np.argsort(kind="stable"); python's sort is cheaper on a few values)
        order = sorted(range(len(d2)), key=d2.__getitem__)[:K]
        n = len(order)
        keys = [now.id_list[i] for i in order]  # slot vehicles' ids
        agent_ids = np.array(keys + [-1] * (K - n), dtype=np.int64)
        pi, two_pi = math.pi, 2 * math.pi
        agents_world[:n] = [(r[0], r[1], (r[2] + pi) % two_pi - pi) for r in map(state_rows.__getitem__, order)]
        # all frames at once: rows of the slot vehicles in every frame (python dict look-ups, K x T of them)
        cells, rows, base = [], [], 0  # cells: flat (slot, time) index k * T + t
        row_of_now = now.row_of
        every = all(f.row_of is row_of_now for f in self.frames)  # every slot vehicle in every frame
        for t, f in enumerate(self.frames):
            if f.row_of is row_of_now:  # the same vehicles in the same rows as now: every slot is there
                if not every:
                    cells.extend(range(t, n * T, T))
                rows.extend([base + r for r in order])
            else:
                row_of = f.row_of
                for k, vid in enumerate(keys):
                    r = row_of.get(vid)
                    if r is not None:
                        cells.append(k * T + t)
                        rows.append(base + r)
            base += len(f.ids)
        states = np.concatenate([f.states for f in self.frames]).take(rows, axis=0)  # [n_hit, 5]
        feats = np.empty((len(rows), AGENT_FEATURES))
        feats[:, 0] = 1.0
        np.subtract(states[:, :2] @ frame._rotation, frame._offset, out=feats[:, 1:3])  # (= frame.points)
        feats[:, 3:5] = frame.vectors(states[:, 3:5])
        # x, y to +-POSITION_CLIP, vx, vy to +-VELOCITY_CLIP in one pass each
        np.minimum(feats[:, 1:5], self._agent_bounds, out=feats[:, 1:5])
        np.maximum(feats[:, 1:5], -self._agent_bounds, out=feats[:, 1:5])
        rel = frame.headings(states[:, 2])
        np.cos(rel, out=feats[:, 5])
        np.sin(rel, out=feats[:, 6])
        if every:  # rows in (t, k) order: every (k, t) cell
            agents[:n] = feats.reshape(T, n, AGENT_FEATURES).transpose(1, 0, 2)
        else:
            agents.reshape(K * T, AGENT_FEATURES)[cells] = feats
        return agents, agents_world, agent_ids

    def _cells(self, frame: EgoFrame, points: np.ndarray) -> np.ndarray:
        """World x, y [2, n] (m; a fresh array, overwritten) -> flat cell indices [n] in a padded grid.

        The points go to the ego frame (the operations of `EgoFrame.xy`, in place) and then to cells. The padded
        grid has rows of W + 2 cells (cell (row, col) at row * (W + 2) + col) and H + 2 rows: rows and columns
        are clipped to [-1, H] and [-1, W], so every point outside the grid lands on a border cell (a spare
        column W or W + 1, rows H and H + 1, or, for row -1, a negative index: numpy counts it from the end, i.e.
        from the last two rows) and the interior cells are exactly the grid's. Clipping the floored floats
        before one integer cast keeps the same cells as flooring to integers and bounds-testing them.
        """
        c = self.config
        x, y = points
        x_sin = x * frame.sin
        x *= frame.cos
        x += y * frame.sin
        x -= frame._offset[0]  # ego x = x cos + y sin - o_x
        y *= frame.cos
        np.subtract(x_sin, y, out=y)
        y -= frame._offset[1]  # ego y = x sin - y cos - o_y
        x -= c.bev_x_range[0]
        x *= 1.0 / self.cell_x  # row (before flooring)
        np.subtract(c.bev_y_range[0], y, out=y)
        if self.cell_y != 1.0:  # (y * 1.0 is y: skip the no-op multiply of the default 1 m columns)
            y *= 1.0 / self.cell_y  # col (before flooring)
        np.floor(points, out=points)
        np.maximum(points, -1.0, out=points)
        if c.bev_rows == c.bev_cols:
            np.minimum(points, float(c.bev_rows), out=points)
        else:
            np.minimum(x, float(c.bev_rows), out=x)
            np.minimum(y, float(c.bev_cols), out=y)
        x *= c.bev_cols + 2.0
        x += y  # (exact: small integers)
        return x.astype(np.int64)

    def _bev(self, frame: EgoFrame, block: _Block, dx: np.ndarray, dy: np.ndarray, d2: np.ndarray) -> np.ndarray:
        """`block`: the tile block around the ego, `dx`, `dy`, `d2`: its samples' offsets [B] (m, world axes, may
        be overwritten) and squared distances [B] (m²) from the ego."""
        c = self.config
        T, H, W = c.history, c.bev_rows, c.bev_cols
        S = (H + 2) * (W + 2)  # cells of one padded grid (see `_cells`)
        frames = self.frames
        # Channel 3, drivable area: the cached stamps across each nearby lane sample (lanes are static, so every
        # frame drawn in the current ego frame has the same drivable area). Channels 0-2: footprints (cached per
        # frame in world coordinates) of all frames. Both point sets go through one transform and one cell pass.
        parts_x, parts_y = [], []
        n_stamps = 0
        if len(d2):
            # Only the samples whose stamps can reach the window (half a lane width + 1 m margin): those in the
            # world-axes bounding box of the window grown by the margin (the window itself when the ego heads
            # along a world axis). A superset is harmless: stamps outside the grid land on border cells.
            lanes = self.lanes
            margin = lanes.max_margin
            (cx, cy), (hx, hy) = self._window_centre, self._window_half
            cos, sin = frame.cos, frame.sin
            ac, as_ = abs(cos), abs(sin)
            half_x, half_y = hx * ac + hy * as_ + margin, hx * as_ + hy * ac + margin  # the box's half sizes
            dx -= cx * cos + cy * sin  # offsets from the window centre (world axes; ego y is mirrored)
            dy -= cx * sin - cy * cos
            dx *= dx  # (squares: compared with the squared half sizes)
            dy *= dy
            in_window = dx <= half_x * half_x
            in_window &= dy <= half_y * half_y
            if self._window_reach + margin > c.map_radius:
                # (else every sample within the window's reach is within the map radius: no test needed)
                in_window &= d2 <= c.map_radius * c.map_radius
            # (compress: cheaper than boolean indexing; the block's stamps are contiguous rows, read in order)
            parts_x.append(block.stamp_x.compress(in_window, axis=0).ravel())
            parts_y.append(block.stamp_y.compress(in_window, axis=0).ravel())
            n_stamps = len(parts_x[0])
        counts = tuple(f.n_boxes for f in frames)
        n_boxes = sum(counts)
        if n_boxes:
            for f in frames:
                parts_x.extend(f.footprint_x)
                parts_y.extend(f.footprint_y)
        bev = np.zeros((T, BEV_CHANNELS, H, W), dtype=np.float32)
        if not parts_x:
            return bev
        n = sum(map(len, parts_x))
        points = np.empty((2, n))  # world x, y of every stamp and footprint point
        np.concatenate(parts_x, out=points[0])
        np.concatenate(parts_y, out=points[1])
        cell = self._cells(frame, points)  # [n] padded grid cells
        if n_stamps:
            drivable = np.zeros(S, dtype=np.float32)
            drivable[cell[:n_stamps]] = 1.0
            bev[:, 3] = drivable[: H * (W + 2)].reshape(H, W + 2)[:, :W]
        if not n_boxes:
            return bev
        # footprints: their points on the grid (in point order) at channel 0 of their box's frame
        grid_cell = self._grid_cell.take(cell[n_stamps:])  # [n_points] row * W + col, -1 off the grid
        on_grid = grid_cell >= 0
        point_box, point_base = self._footprint_layout(counts)  # [n_points] box number, its frame's offset
        flat = grid_cell.compress(on_grid)
        flat += point_base.compress(on_grid)
        owner = point_box.compress(on_grid)  # the box of each footprint point on the grid
        velocity = np.concatenate([part for f in frames for part in f.footprint_velocity])  # [n_boxes, 2]
        rel_v = _clip(frame.vectors(velocity - frames[-1].ego[3:5]) * (1.0 / c.bev_velocity_scale), 1.0)
        rel_v = rel_v.take(owner, axis=0).T
        out = bev.reshape(-1)
        out[flat] = 1.0
        flat += H * W
        out[flat] = rel_v[0]  # (duplicate cells: the last point wins)
        flat += H * W
        out[flat] = rel_v[1]
        return bev

    def _footprint_layout(self, counts: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Per footprint point of boxes `counts` per frame [n_boxes * F]: its box number and the offset of channel 0
        of its frame in the flat bev (cached: the counts rarely change)."""
        layout = self._layouts.get(counts)
        if layout is None:
            if len(self._layouts) >= 64:  # (bounded: a long run meets many vehicle counts)
                self._layouts.clear()
            n_foot = len(self._FOOT_UX)
            box = np.repeat(np.arange(sum(counts), dtype=np.int64), n_foot)
            base = np.repeat(self._frame_base[: len(counts)], [n * n_foot for n in counts])
            layout = self._layouts[counts] = (box, base)
        return layout

    def _map(self, frame: EgoFrame, block: _Block, d2: np.ndarray) -> np.ndarray:
        """`block`: the tile block around the ego, `d2`: its samples' squared distances to the ego [B] (m²).

        The M lanes nearest the ego, nearest first; a lane's distance is that of its nearest sample within the
        map radius, ties broken by block position (the first such sample in block order), which also picks the
        sample each lane's points are measured from (as a stable sort of all nearby samples by distance would).
        """
        c = self.config
        out = np.zeros((c.map_lanes, c.map_points, MAP_FEATURES), dtype=np.float32)
        if not len(d2):
            return out
        lanes = self.lanes
        # Per run (a stretch of one lane's samples, runs are disjoint intervals of block positions): its minimum
        # distance. Runs ordered by (minimum, run position) = a stable sort; a lane's first run in that order
        # holds its nearest sample (first in block order among equals), and the lanes' order of first appearance
        # is their order by (distance, block position of that sample).
        mins = np.minimum.reduceat(d2, block.run_starts).tolist()  # [R] m²
        r2 = c.map_radius * c.map_radius
        chosen: list[int] = []  # lanes, nearest first
        samples: list[int] = []  # block position of each chosen lane's nearest sample
        for r in sorted(range(len(mins)), key=mins.__getitem__):  # (python's sort is stable)
            if mins[r] > r2:
                break  # (this run and all later ones have no sample within the radius)
            lane_r = block.run_lane[r]
            if lane_r in chosen:
                continue
            a, b = block.run_bounds[r]
            chosen.append(lane_r)
            samples.append(a + int(d2[a:b].argmin()))  # argmin: the first of equal minima
            if len(chosen) == c.map_lanes:
                break
        if not chosen:
            return out
        m = len(chosen)
        info = lanes.lane_table.take(chosen, axis=0)  # [m, 3]: last valid s, last sample, first sample of each lane
        s = block.s.take(samples)[:, None] + self.map_offsets  # [m, P] m along each lane
        valid = (s >= -1e-6) & (s <= info[:, 0:1])
        # sample index of each point: rint(s / spacing) clipped to the lane's samples (float64 holds these
        # integers exactly, so clipping before the integer cast is the same as after)
        k = np.rint(s / lanes.spacing if lanes.spacing != 1.0 else s)  # (s / 1.0 is s)
        np.minimum(k, info[:, 1:2], out=k)
        np.maximum(k, 0.0, out=k)
        k += info[:, 2:3]
        xyh = lanes.xyh.take(k.astype(np.int64), axis=1)  # [3, m, P] world x, y, heading of each point
        # features first (contiguous [m, P] planes), moved last by the final copy; the old layout's
        # "feats[..., 0] = 1, feats *= valid" is feats[0] = valid and the other features times valid
        feats = np.empty((MAP_FEATURES, m, c.map_points))
        feats[0] = valid
        frame.xy_stacked(xyh[:2], out=feats[1:3])
        _clip(feats[1:3], POSITION_CLIP)
        rel = frame.headings(xyh[2])
        np.cos(rel, out=feats[3])
        np.sin(rel, out=feats[4])
        feats[1:] *= valid
        out[:m] = feats.transpose(1, 2, 0)
        return out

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

    def _straight(self, lane: Any) -> tuple[float, float, float, float, float] | None:
        """(start x, start y, direction x, direction y, length) of a StraightLane as python floats, else None
        (cached per lane object; the lanes are kept alive by the lane cache)."""
        key = id(lane)
        if key not in self._straights:
            straight = None
            if type(lane) is _straight_lane():
                straight = (*lane.start.tolist(), *lane.direction.tolist(), float(lane.length))
            self._straights[key] = (lane, straight)
        return self._straights[key][1]

    def _ref_points(self, env: Any, frame: EgoFrame) -> np.ndarray:
        c = self.config
        ego = env.vehicle
        network = env.road.network
        index = tuple(getattr(ego, "target_lane_index", None) or ego.lane_index)
        lane = network.get_lane(index)
        cached_lane, local = self._local
        if lane is not cached_lane:
            local = lane.local_coordinates(ego.position)
        s = float(local[0])
        straight = self._straight(lane)
        if straight is not None and s + self._ref_distance_list[-1] <= straight[4]:
            # All on the current straight lane (the common case): StraightLane.position and frame.xy on python
            # floats (the same operations as on arrays, in the same order; no fused multiply-add in python).
            sx, sy, ux, uy, _ = straight
            cos, sin = frame.cos, frame.sin
            ox, oy = frame.offset
            bound = POSITION_CLIP
            rows = []
            for distance in self._ref_distance_list:
                target = s + distance
                wx, wy = sx + target * ux, sy + target * uy
                rows.append((
                    1.0,
                    max(min(wx * cos + wy * sin - ox, bound), -bound),
                    max(min(wx * sin - wy * cos - oy, bound), -bound),
                ))
            return np.array(rows, dtype=np.float32)
        out = np.zeros((c.ref_points, REF_FEATURES), dtype=np.float32)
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

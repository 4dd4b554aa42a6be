"""Lane centre-lines sampled once per road, bucketed into square tiles: `LaneCache` and its `TileBlock`s.

Lane centre-lines are static within an episode, so they are sampled once per road (world frame, every
`lane_sample_spacing` m) and bucketed into tiles; each step only gathers the block of tiles around the ego
(cached per tile block). The map and the BEV's drivable area are built from these samples.
"""

from __future__ import annotations

import bisect
import math
from typing import Any, Iterator

import numpy as np
from highway_env.road.lane import CircularLane, SineLane, StraightLane

from envs.observation.config import STAMPS_ACROSS


def network_lanes(network: Any) -> Iterator[tuple[Any, Any, int, Any]]:
    """(from node, to node, lane id, lane) of every lane of a highway-env road network, in graph order."""
    for _from, tos in network.graph.items():
        for _to, lanes in tos.items():
            for lane_id, lane in enumerate(lanes):
                yield _from, _to, lane_id, lane


def sample_lane(lane: Any, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre-line world positions [n, 2] (m) and headings [n] (rad) of `lane` at longitudinal `s` (m)."""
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


class TileBlock:
    """The lane samples of a block of tiles, in tile order then sample index order, and their lane runs.

    Runs: stretches of consecutive block samples on one lane (a lane crossing several tiles has several runs).
    Runs are disjoint intervals of block positions, so comparing two runs' positions compares the positions of
    every sample in them: `ObservationBuilder._map` picks lanes from per-run minima with the same tie-breaking
    as a stable sort.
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
        for _from, _to, lane_id, lane in network_lanes(network):
            length = float(lane.length)
            s = np.arange(0.0, length + 1e-6, spacing)
            xy, heading = sample_lane(lane, s)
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
        # as one float64 table [L, 3] so that `ObservationBuilder._map` gathers the selected lanes' rows at once (exact integers)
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
        # tile block (x0, x1, y0, y1) -> TileBlock (see `nearby`: the ego keeps a block while it stays in a tile)
        self._blocks: dict[tuple[int, int, int, int], TileBlock] = {}

    def _block(self, key: tuple[int, int, int, int]) -> TileBlock:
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
            block = self._blocks[key] = TileBlock(*arrays, runs, run_lane)
        return block

    def _sorted_arrays(self) -> tuple[np.ndarray, ...]:
        return (self._order, self._sorted_x, self._sorted_y, self._sorted_s, self._sorted_stamp_x,
                self._sorted_stamp_y)

    def nearby(self, position: np.ndarray, radius: float) -> tuple[TileBlock, np.ndarray, np.ndarray, np.ndarray]:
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

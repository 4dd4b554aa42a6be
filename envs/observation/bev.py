"""`bev`: the bird's-eye raster of the last T frames, every frame drawn in the current ego frame.

Channels: 0 occupancy of other vehicles' and obstacles' footprints, 1-2 their velocity relative to the ego
(ego x, y), 3 the drivable area (stamps across every lane sample near the ego). Both point sets go through
one transform to the ego frame and one pass to cells of a grid padded with a border (see `_cells`).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from envs.observation.config import BEV_CHANNELS, ObservationConfig
from envs.observation.geometry import EgoFrame, clip_in_place
from envs.observation.lanes import LaneCache, TileBlock
from envs.observation.world import FOOTPRINT_UX, WorldFrame


class BevRasterizer:
    """Draws the `bev` field for one `ObservationConfig` (grid geometry and index tables computed once)."""

    def __init__(self, config: ObservationConfig) -> None:
        self.config = c = config
        self.cell_x = (c.bev_x_range[1] - c.bev_x_range[0]) / c.bev_rows  # [m] per row
        self.cell_y = (c.bev_y_range[0] - c.bev_y_range[1]) / c.bev_cols  # [m] per col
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
        x -= frame.offset_array[0]  # ego x = x cos + y sin - o_x
        y *= frame.cos
        np.subtract(x_sin, y, out=y)
        y -= frame.offset_array[1]  # ego y = x sin - y cos - o_y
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

    def draw(
        self, frame: EgoFrame, frames: Sequence[WorldFrame], lanes: LaneCache, block: TileBlock, dx: np.ndarray,
        dy: np.ndarray, d2: np.ndarray,
    ) -> np.ndarray:
        """`bev` [T, C, H, W] of `frames` (oldest first), all drawn in `frame`, the current ego frame.

        `lanes`: the road's lane cache; `block`: its tile block around the ego, `dx`, `dy`, `d2`: the block
        samples' offsets [B] (m, world axes, may be overwritten) and squared distances [B] (m²) from the ego."""
        c = self.config
        T, H, W = c.history, c.bev_rows, c.bev_cols
        S = (H + 2) * (W + 2)  # cells of one padded grid (see `_cells`)
        # Channel 3, drivable area: the cached stamps across each nearby lane sample (lanes are static, so every
        # frame drawn in the current ego frame has the same drivable area). Channels 0-2: footprints (cached per
        # frame in world coordinates) of all frames. Both point sets go through one transform and one cell pass.
        parts_x, parts_y = [], []
        n_stamps = 0
        if len(d2):
            # Only the samples whose stamps can reach the window (half a lane width + 1 m margin): those in the
            # world-axes bounding box of the window grown by the margin (the window itself when the ego heads
            # along a world axis). A superset is harmless: stamps outside the grid land on border cells.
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
        rel_v = clip_in_place(frame.vectors(velocity - frames[-1].ego[3:5]) * (1.0 / c.bev_velocity_scale), 1.0)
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
            n_foot = len(FOOTPRINT_UX)
            box = np.repeat(np.arange(sum(counts), dtype=np.int64), n_foot)
            base = np.repeat(self._frame_base[: len(counts)], [n * n_foot for n in counts])
            layout = self._layouts[counts] = (box, base)
        return layout

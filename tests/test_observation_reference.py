"""ObservationBuilder's optimised map and BEV against plain reference implementations (bit for bit).

The references do the same floating-point operations per value as the builder, without its shortcuts
(tile blocks, lane runs, window pre-filters, padded grids): every sample within the map radius, a stable
sort of all of them by distance, every stamp and footprint point written one by one.
"""

from __future__ import annotations

import numpy as np
import pytest

from envs.make import make_raw_env
from envs.observation import (
    MAP_FEATURES,
    POSITION_CLIP,
    STAMPS_ACROSS,
    EgoFrame,
    ObservationBuilder,
)
from envs.observation.world import FOOTPRINT_UX


def _within_radius(lanes, x, y, radius):
    """Sample indices within `radius` of (x, y), in tile order then sample order (the tie-breaking order), and
    their squared distances."""
    t = lanes.tile_size
    tiles = np.floor(lanes.xy / t).astype(np.int64)
    idx = np.lexsort((np.arange(len(lanes.x)), tiles[:, 1], tiles[:, 0]))
    dx, dy = lanes.x[idx] - x, lanes.y[idx] - y
    d2 = dx * dx + dy * dy
    keep = d2 <= radius * radius
    return idx[keep], d2[keep]


def _reference_map(builder, frame):
    c, lanes = builder.config, builder.lanes
    out = np.zeros((c.map_lanes, c.map_points, MAP_FEATURES), dtype=np.float32)
    near, d2 = _within_radius(lanes, *frame.origin.tolist(), c.map_radius)
    chosen, samples = [], []
    for j in near[np.argsort(d2, kind="stable")]:
        lane = int(lanes.lane_of[j])
        if lane not in chosen:
            chosen.append(lane)
            samples.append(j)
    for m, (lane, j) in enumerate(zip(chosen[: c.map_lanes], samples)):
        s = lanes.s[j] + builder.map_offsets
        valid = (s >= -1e-6) & (s <= lanes.length_hi[lane])
        k = np.clip(np.rint(s / lanes.spacing), 0, lanes.n_samples[lane] - 1).astype(np.int64) + lanes.offsets[lane]
        px, py = frame.xy(lanes.x[k], lanes.y[k])
        rel = frame.headings(lanes.heading[k].copy())
        feats = np.stack([np.ones_like(px), np.clip(px, -POSITION_CLIP, POSITION_CLIP),
                          np.clip(py, -POSITION_CLIP, POSITION_CLIP), np.cos(rel), np.sin(rel)], axis=-1)
        out[m] = feats * valid[:, None]
    return out


def _cell(builder, ex, ey):
    """Ego-frame point -> (row, col) of the BEV grid, or None (the builder's operations, one point at a time)."""
    c = builder.config
    row = int(np.floor((ex - c.bev_x_range[0]) * (1.0 / builder.raster.cell_x)))
    col = c.bev_y_range[0] - ey
    if builder.raster.cell_y != 1.0:
        col *= 1.0 / builder.raster.cell_y
    col = int(np.floor(col))
    return (row, col) if 0 <= row < c.bev_rows and 0 <= col < c.bev_cols else None


def _reference_bev(builder, frame):
    c, lanes = builder.config, builder.lanes
    T, H, W = c.history, c.bev_rows, c.bev_cols
    bev = np.zeros((T, 4, H, W), dtype=np.float32)
    near, _ = _within_radius(lanes, *frame.origin.tolist(), c.map_radius)
    across = lanes.widths[lanes.lane_of[near]][:, None] * np.linspace(-0.5, 0.5, STAMPS_ACROSS)[None, :]
    sx = lanes.x[near][:, None] + across * lanes.normal[near, 0:1]
    sy = lanes.y[near][:, None] + across * lanes.normal[near, 1:2]
    ex, ey = frame.xy(sx.ravel(), sy.ravel())
    for cell in {_cell(builder, a, b) for a, b in zip(ex.tolist(), ey.tolist())} - {None}:
        bev[:, 3][(slice(None), *cell)] = 1.0
    # relative velocities of every frame's boxes (one matrix product, as the builder: BLAS results are per call)
    velocity = np.concatenate([part for f in builder.frames for part in f.footprint_velocity])
    ego_v = np.asarray(builder.frames[-1].ego[3:5])
    rel_v = np.clip(frame.vectors(velocity - ego_v) * (1.0 / c.bev_velocity_scale), -1.0, 1.0)
    n_foot, box = len(FOOTPRINT_UX), 0
    for t, f in enumerate(builder.frames):
        px, py = frame.xy(np.concatenate(f.footprint_x), np.concatenate(f.footprint_y))
        for i, (a, b) in enumerate(zip(px.tolist(), py.tolist())):  # point by point: the last one wins
            cell = _cell(builder, a, b)
            if cell is not None:
                bev[t, 0][cell] = 1.0
                bev[t, 1][cell] = rel_v[box + i // n_foot, 0]
                bev[t, 2][cell] = rel_v[box + i // n_foot, 1]
        box += f.n_boxes
    return bev


def _poses(builder, rng, n):
    """Ego poses on lane samples (equidistant neighbour lanes: ties) and near them, with varied headings."""
    lanes = builder.lanes
    for j in rng.choice(len(lanes.x), n, replace=False):
        x, y, h = lanes.x[j], lanes.y[j], lanes.heading[j]
        yield float(x), float(y), float(h)
        yield float(x + rng.normal(0, 2)), float(y + rng.normal(0, 2)), float(h + rng.normal(0, 0.5))


@pytest.mark.parametrize("name", ["highway", "merge", "roundabout", "two-way", "intersection"])
def test_map_and_bev_match_the_references(name):
    env = make_raw_env(name)
    env.reset(seed=3)
    road = env.unwrapped
    builder = ObservationBuilder()
    builder.reset(road)
    rng = np.random.default_rng(0)
    for _ in range(3):  # a history of different frames (footprints)
        env.step(int(rng.integers(0, 5)))
        builder.build(road)
    for x, y, h in _poses(builder, rng, 12):
        frame = EgoFrame(x, y, h)
        block, dx, dy, d2 = builder.lanes.nearby((x, y), builder.config.map_radius)
        got = builder._map(frame, block, d2)
        want = _reference_map(builder, frame)
        assert got.tobytes() == want.tobytes(), (name, x, y, h)
        got = builder.raster.draw(frame, builder.frames, builder.lanes, block, dx, dy, d2)
        want = _reference_bev(builder, frame)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), (name, x, y, h)
    env.close()


def test_near_d2_is_every_sample_within_the_radius_in_tile_order():
    env = make_raw_env("roundabout")
    env.reset(seed=0)
    builder = ObservationBuilder()
    builder.reset(env.unwrapped)
    lanes = builder.lanes
    for x, y in [(0.0, 0.0), (37.5, -12.0), (-80.0, 5.0), (500.0, 500.0)]:
        idx, d2 = lanes.near_d2(np.array([x, y]), 60.0)
        want_idx, want_d2 = _within_radius(lanes, x, y, 60.0)
        np.testing.assert_array_equal(idx, want_idx)
        np.testing.assert_array_equal(d2, want_d2)
    env.close()

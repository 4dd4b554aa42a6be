"""`ObservationBuilder`: the structured observation of a highway-env env, one call per policy step.

It records the world (`WorldRecorder`), keeps the last T frames, and builds `ego`, `agents` and `map` here,
`bev` with `BevRasterizer` and `nav` with `Navigator`, all in the current ego frame (`EgoFrame`).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from envs.observation.bev import BevRasterizer
from envs.observation.config import (
    MAP_FEATURES,
    N_COMMANDS,
    POSITION_CLIP,
    VELOCITY_CLIP,
    ObservationConfig,
)
from envs.observation.geometry import EgoFrame, clip_in_place
from envs.observation.lane_pool import lane_cache_for
from envs.observation.lanes import LaneCache, TileBlock
from envs.observation.navigation import Navigator
from envs.observation.world import WorldFrame, WorldRecorder


class ObservationBuilder:
    """Builds the structured observation of one highway-env env; call `reset(env)` then `build(env)`."""

    def __init__(self, config: ObservationConfig | None = None) -> None:
        self.config = config or ObservationConfig()
        c = self.config
        self.map_offsets = c.map_start + c.map_spacing * np.arange(c.map_points)  # [P] m
        self.lanes: LaneCache | None = None
        self.frames: deque[WorldFrame] = deque(maxlen=c.history)
        self.recorder = WorldRecorder()
        self.raster = BevRasterizer(c)
        self.navigator = Navigator(c)
        # per agent feature 1..4 (x, y, vx, vy): the clip bound
        self._agent_bounds = np.array([POSITION_CLIP, POSITION_CLIP, VELOCITY_CLIP, VELOCITY_CLIP])

    # ------------------------------------------------------------------ episode bookkeeping
    def reset(self, env: Any) -> dict[str, np.ndarray]:
        """Cache the (static) lanes of the new episode's road and return the first observation."""
        self.lanes = lane_cache_for(env.road.network, self.config.lane_sample_spacing, self.config.tile_size)
        self.frames.clear()
        self.recorder.reset(1.0 / float(env.config["policy_frequency"]))
        self.navigator.reset(env)
        frame = self.recorder.snapshot(env, previous=None, intent=self.config.agent_intent)
        for _ in range(self.config.history):
            self.frames.append(frame)
        return self._observe(env)

    def build(self, env: Any) -> dict[str, np.ndarray]:
        """Record the current world state and return the observation (call once per policy step)."""
        if self.lanes is None:
            raise RuntimeError("ObservationBuilder.build called before reset")
        self.frames.append(self.recorder.snapshot(env, previous=self.frames[-1], intent=self.config.agent_intent))
        return self._observe(env)

    @property
    def route(self) -> list[tuple]:
        """The ego's planned route at reset: lane indices (from, to, id), current lane first."""
        return list(self.navigator.route)

    @property
    def command(self) -> int:
        """The route command of this episode (COMMAND_FOLLOW, ...), before any per-scenario override."""
        return self.navigator.command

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
        out["bev"] = self.raster.draw(frame, self.frames, self.lanes, block, dx, dy, d2)
        out["map"] = self._map(frame, block, d2)
        command = np.array([float(i == self.navigator.command) for i in range(N_COMMANDS)], dtype=np.float32)
        ref_points = self.navigator.ref_points(env, frame, self.recorder.ego_lane_local)
        out["nav"] = {"command": command, "ref_points": ref_points}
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
        F = c.agent_features
        agents = np.zeros((K, T, F), dtype=np.float32)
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
        feats = np.empty((len(rows), F))
        feats[:, 0] = 1.0
        np.subtract(states[:, :2] @ frame.rotation, frame.offset_array, out=feats[:, 1:3])  # (= frame.points)
        feats[:, 3:5] = frame.vectors(states[:, 3:5])
        # x, y to +-POSITION_CLIP, vx, vy to +-VELOCITY_CLIP in one pass each
        np.minimum(feats[:, 1:5], self._agent_bounds, out=feats[:, 1:5])
        np.maximum(feats[:, 1:5], -self._agent_bounds, out=feats[:, 1:5])
        rel = frame.headings(states[:, 2])
        np.cos(rel, out=feats[:, 5])
        np.sin(rel, out=feats[:, 6])
        if c.agent_intent:
            feats[:, 7:] = np.concatenate([f.intents for f in self.frames]).take(rows, axis=0)
        if every:  # rows in (t, k) order: every (k, t) cell
            agents[:n] = feats.reshape(T, n, F).transpose(1, 0, 2)
        else:
            agents.reshape(K * T, F)[cells] = feats
        return agents, agents_world, agent_ids

    def _map(self, frame: EgoFrame, block: TileBlock, d2: np.ndarray) -> np.ndarray:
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
        clip_in_place(feats[1:3], POSITION_CLIP)
        rel = frame.headings(xyh[2])
        np.cos(rel, out=feats[3])
        np.sin(rel, out=feats[4])
        feats[1:] *= valid
        out[:m] = feats.transpose(1, 2, 0)
        return out

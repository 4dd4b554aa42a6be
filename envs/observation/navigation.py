"""`nav`: the ego's planned route, the route command and the reference points along the route ahead.

Routes only exist in the intersection and roundabout (highway-env's `vehicle.route`); elsewhere the ego's
current lane is the route and the reference points follow the lanes' deterministic successors.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from highway_env.road.lane import StraightLane

from envs.observation.config import (
    COMMAND_FOLLOW,
    COMMAND_LEFT,
    COMMAND_RIGHT,
    COMMAND_STRAIGHT,
    POSITION_CLIP,
    REF_FEATURES,
    ObservationConfig,
)
from envs.observation.geometry import EgoFrame, clip_in_place, wrap_to_pi


def connecting_lane(network: Any, index: tuple, _from: str, _to: str) -> int:
    """The lane of road (_from, _to) whose start is nearest the end of lane `index` (as highway-env's next_lane)."""
    lane = network.get_lane(index)
    end = lane.position(lane.length, 0.0)
    starts = [next_lane.position(0.0, 0.0) for next_lane in network.graph[_from][_to]]
    return int(np.argmin([float(np.sum((np.asarray(p) - end) ** 2)) for p in starts]))


class Navigator:
    """The route of one episode (`reset(env)`), its command, and the reference points of every step."""

    def __init__(self, config: ObservationConfig) -> None:
        self.config = config
        self.ref_distances = config.ref_spacing * (1 + np.arange(config.ref_points))  # [R] m
        self._ref_distance_list: list[float] = self.ref_distances.tolist()
        self.route: list[tuple] = []  # lane indices (from, to, id), the ego's lane at reset first
        self.command = COMMAND_FOLLOW
        self._straights: dict[int, tuple[Any, tuple | None]] = {}  # see `_straight` (per episode)

    def reset(self, env: Any) -> None:
        """Plan the new episode's route from the ego's lane and highway-env's route."""
        self._straights = {}
        self.route = self._initial_route(env)
        self.command = self._route_command(env)

    def _initial_route(self, env: Any) -> list[tuple]:
        """The ego's lane, then the segments of its planned route (highway-env's `route`), lane ids resolved."""
        ego = env.vehicle
        network = env.road.network
        route = [tuple(ego.lane_index)]
        for index in getattr(ego, "route", None) or []:
            if tuple(index[:2]) == route[-1][:2]:
                continue
            lane_id = index[2]
            if lane_id is None:
                lane_id = connecting_lane(network, route[-1], index[0], index[1])
            route.append((index[0], index[1], lane_id))
        return route

    def _route_command(self, env: Any) -> int:
        """The command of the whole route: the heading change from its first lane's start to its last lane's end."""
        if len(self.route) < 2:
            return COMMAND_FOLLOW
        network = env.road.network
        first, last = network.get_lane(self.route[0]), network.get_lane(self.route[-1])
        # highway-env headings increase clockwise on screen; ego frame left = positive.
        change = -float(wrap_to_pi(last.heading_at(last.length) - first.heading_at(0.0)))
        if change > math.pi / 4:
            return COMMAND_LEFT
        if change < -math.pi / 4:
            return COMMAND_RIGHT
        return COMMAND_STRAIGHT

    def _next_lane(self, network: Any, index: tuple) -> tuple | None:
        """The lane after `index`: the route's next segment, else a deterministic successor."""
        for a, b in zip(self.route[:-1], self.route[1:]):
            if a[:2] == index[:2]:
                return (b[0], b[1], connecting_lane(network, index, b[0], b[1]))
        successors = network.graph.get(index[1], {})
        if not successors:
            return None
        _to = sorted(successors)[0]
        return (index[1], _to, connecting_lane(network, index, index[1], _to))

    def _straight(self, lane: Any) -> tuple[float, float, float, float, float] | None:
        """(start x, start y, direction x, direction y, length) of a StraightLane as python floats, else None
        (cached per lane object; the lanes are kept alive by the lane cache)."""
        key = id(lane)
        if key not in self._straights:
            straight = None
            if type(lane) is StraightLane:
                straight = (*lane.start.tolist(), *lane.direction.tolist(), float(lane.length))
            self._straights[key] = (lane, straight)
        return self._straights[key][1]

    def ref_points(self, env: Any, frame: EgoFrame, ego_lane_local: tuple[Any, Any]) -> np.ndarray:
        """`nav.ref_points` [R, 3]: [valid, x m, y m] in `frame` on the route ahead, following the ego's target
        lane then the route. `ego_lane_local`: (the ego's lane, its local coordinates on it), reused when the
        target lane is that lane."""
        c = self.config
        ego = env.vehicle
        network = env.road.network
        index = tuple(getattr(ego, "target_lane_index", None) or ego.lane_index)
        lane = network.get_lane(index)
        cached_lane, local = ego_lane_local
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
            out[:n, 1:] = clip_in_place(frame.points(np.asarray(world, dtype=np.float64)), POSITION_CLIP)
        return out

"""The world state the observation is drawn from, recorded once per policy step as a `WorldFrame`.

`WorldRecorder.snapshot` reads the ego and every other vehicle and static obstacle of a highway-env env:
world-frame states, sizes, vehicle ids that stay the same within an episode, and the footprint points the
BEV rasterises. Everything that does not change between steps (the vehicles' footprint template while the
same vehicles are on the road, static obstacles) is reused from the previous frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.observation.config import ACCEL_CLIP, LATERAL_OFFSET_CLIP, SPEED_CLIP, YAW_RATE_CLIP
from envs.observation.geometry import clamp
from envs.observation.intent import intent_one_hots

# Footprint template in units of (length, width): 1 m x 0.5 m spacing for a 5 m x 2 m car (cells: 2 m x 1 m).
_FOOTPRINT_U = np.stack(
    np.meshgrid(np.linspace(-0.5, 0.5, 6), np.linspace(-0.5, 0.5, 5), indexing="ij"), -1
).reshape(-1, 2)
FOOTPRINT_UX, FOOTPRINT_UY = np.ascontiguousarray(_FOOTPRINT_U[:, 0]), np.ascontiguousarray(_FOOTPRINT_U[:, 1])


@dataclass
class WorldFrame:
    """World state at one policy step."""

    ego: tuple[float, float, float, float, float]  # x m, y m, heading rad, vx m/s, vy m/s
    ego_features: tuple[float, float, float, float]  # speed, yaw rate, acceleration, lateral offset (ego-frame signs)
    ids: np.ndarray  # [N] int64 stable vehicle ids
    states: np.ndarray  # [N, 5] x, y, heading, vx, vy (world)
    sizes: np.ndarray  # [N, 2] length, width [m]
    obstacles: np.ndarray  # [O, 5] static objects, same layout as states
    obstacle_sizes: np.ndarray  # [O, 2]
    row_of: dict[int, int]
    # footprints as flat parts (vehicles [N * F], then the static obstacles [O * F] if any), concatenated by
    # `BevRasterizer.draw`
    footprint_x: tuple[np.ndarray, ...]  # world x of points covering each vehicle's / obstacle's box (m)
    footprint_y: tuple[np.ndarray, ...]  # world y of the same points (m)
    footprint_velocity: tuple[np.ndarray, ...]  # [N, 2] / [O, 2] world velocity of each footprint's owner (m/s)
    id_list: list[int] | None = None  # `ids` as a list (the next frame reuses ids, sizes, row_of if unchanged)
    foot_local: tuple[np.ndarray, np.ndarray] | None = None  # vehicle-frame footprint x, y [N, F] (m), from sizes
    n_boxes: int = 0  # N + O
    state_rows: list[tuple[float, ...]] | None = None  # `states` as python rows (agent distances, agents_world)
    intents: np.ndarray | None = None  # [N, 3] turn intent one-hots (left, straight, right); only with `intent`


def state_rows(objects: Any) -> list[tuple[float, float, float, float, float]]:
    """(x, y, heading, vx, vy) of each object (world), python floats."""
    rows = []
    cos, sin = math.cos, math.sin
    for o in objects:
        x, y = o.position.tolist()
        heading, speed = o.heading, o.speed
        rows.append((x, y, float(heading), float(speed * cos(heading)), float(speed * sin(heading))))
    return rows


def state_array(rows: list[tuple[float, ...]]) -> np.ndarray:
    """`state_rows` as an array [n, 5]."""
    return np.array(rows, dtype=np.float64) if rows else np.zeros((0, 5))


def box_sizes(objects: Any) -> np.ndarray:
    """Sizes [n, 2] (length, width, m) of objects."""
    return np.array([(o.LENGTH, o.WIDTH) for o in objects], dtype=np.float64) if objects else np.zeros((0, 2))


def footprint_local(sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle-frame x, y [n, F] (m) of the footprint points of boxes of sizes [n, 2] (m)."""
    return sizes[:, 0:1] * FOOTPRINT_UX, sizes[:, 1:2] * FOOTPRINT_UY


def footprints(
    boxes: np.ndarray, sizes: np.ndarray, local: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World x, y [n, F] of the footprint points of boxes [n, >=3] (x, y, heading) of sizes [n, 2] (m)."""
    lx, ly = footprint_local(sizes) if local is None else local  # [n, F] vehicle frame (m)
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


class WorldRecorder:
    """Turns the road state of a highway-env env into one `WorldFrame` per policy step (`reset` per episode)."""

    def __init__(self) -> None:
        self._no_obstacles = (np.zeros((0, 5)), np.zeros((0, 2)))  # (obstacle states, sizes) of roads without any
        self.reset(1.0)

    def reset(self, dt: float) -> None:
        """Forget the last episode's vehicles and obstacles; `dt` [s] is the policy period."""
        self._dt = dt
        self._ids: dict[int, int] = {}
        self._alive: list[Any] = []
        self._objects: tuple | None = None
        self._objects_alive: tuple = ()
        # (ego lane, the ego's local coordinates on it) of the last snapshot: reused by the reference points
        self.ego_lane_local: tuple[Any, Any] = (None, None)

    def _vehicle_id(self, vehicle: Any) -> int:
        key = id(vehicle)
        if key not in self._ids:
            self._ids[key] = len(self._ids)
            # keep the object alive so that its id() cannot be reused by a new vehicle this episode
            self._alive.append(vehicle)
        return self._ids[key]

    def snapshot(self, env: Any, previous: WorldFrame | None, intent: bool = False) -> WorldFrame:
        """The world now; `previous`: the frame of the last policy step (None at reset). With `intent`,
        also every other vehicle's turn intent (envs/observation/intent.py)."""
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
        self.ego_lane_local = (ego.lane, local)
        lateral = -float(local[1])  # highway-env's r is positive to the right
        ego_features = (
            clamp(speed, SPEED_CLIP),
            clamp(yaw_rate, YAW_RATE_CLIP),
            clamp(accel, ACCEL_CLIP),
            clamp(lateral, LATERAL_OFFSET_CLIP),
        )
        others = [v for v in env.road.vehicles if v is not ego]
        ids_of = self._ids
        id_list = [ids_of.get(id(v), -1) for v in others]
        if -1 in id_list:  # (new vehicles)
            id_list = [self._vehicle_id(v) for v in others]
        rows = state_rows(others)  # (also kept as python floats: agent distances, agents_world)
        states = state_array(rows)
        if previous is not None and previous.id_list == id_list and id_list:
            # the same vehicles as the last frame: their ids, sizes and footprint template are unchanged
            ids, sizes, row_of, foot_local = previous.ids, previous.sizes, previous.row_of, previous.foot_local
        else:
            sizes = box_sizes(others)
            ids = np.array(id_list, dtype=np.int64)
            row_of = dict(zip(id_list, range(len(id_list))))
            foot_local = footprint_local(sizes)
        footprint_x, footprint_y = footprints(states, sizes, foot_local)
        # static objects never move (highway-env steps vehicles only): their states and footprints are cached
        solid = tuple(o for o in env.road.objects if getattr(o, "solid", True))
        if solid:
            key = tuple(map(id, solid))
            if self._objects is None or self._objects[0] != key:
                self._objects_alive = solid  # keep them alive: their id() identifies them
                o_states, o_sizes = state_array(state_rows(solid)), box_sizes(solid)
                o_x, o_y = footprints(o_states, o_sizes)
                self._objects = (key, o_states, o_sizes, o_x.ravel(), o_y.ravel(), o_states[:, 3:5])
            _, obstacles, obstacle_sizes, o_x, o_y, o_v = self._objects
            footprint_x = (footprint_x.ravel(), o_x)
            footprint_y = (footprint_y.ravel(), o_y)
            velocity = (states[:, 3:5], o_v)
        else:
            obstacles, obstacle_sizes = self._no_obstacles
            footprint_x, footprint_y, velocity = (footprint_x.ravel(),), (footprint_y.ravel(),), (states[:, 3:5],)
        intents = intent_one_hots(others, env.road.network) if intent else None
        return WorldFrame(
            ego_state, ego_features, ids, states, sizes, obstacles, obstacle_sizes, row_of,
            footprint_x, footprint_y, velocity,
            id_list=id_list, foot_local=foot_local, n_boxes=len(rows) + len(obstacles), state_rows=rows,
            intents=intents,
        )

"""What the rule driver predicts: the other vehicles along their lanes and routes, and its own dynamics.

No prediction draws random numbers from the simulator's generators.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from envs.observation.geometry import wrap_to_pi

VEHICLE_LENGTH = 5.0  # [m] highway-env Vehicle.LENGTH
VEHICLE_WIDTH = 2.0  # [m] highway-env Vehicle.WIDTH


def extend_route(network: Any, route: list, lane_index: Any, length: float, pref_id: int | None = None) -> list:
    """Append lanes after the end of `route` until it is `length` metres long from its start.

    Where the network branches, the branch with the smallest heading change is taken (vehicles
    keep to their road: the ring of a roundabout, the straight on at a junction). No randomness.
    """
    # Resolve unknown lane ids (None) to the current id where that lane exists (highway-env's
    # position_heading_along_route only checks this on the first segment).
    # `pref_id` replaces the current id on the segments after the current one (a hypothesis).
    resolved = []
    for k, (_from, _to, _id) in enumerate(route):
        n_lanes = len(network.graph[_from][_to])
        if _id is None or (k > 0 and pref_id is not None):
            _id = lane_index[2] if (pref_id is None or k == 0) else pref_id
        resolved.append((_from, _to, int(min(_id, n_lanes - 1))))
    route = resolved
    total = sum(network.get_lane(r).length for r in route)
    for _ in range(6):
        if total >= length:
            break
        _from, _to, _id = route[-1]
        want = _id if pref_id is None else pref_id
        nexts = network.graph.get(_to, {})
        if not nexts:
            break
        end_heading = network.get_lane((_from, _to, _id)).heading_at(network.get_lane((_from, _to, _id)).length)
        best = None
        for nxt, lanes in nexts.items():
            nid = min(want, len(lanes) - 1)
            if nxt == _from and len(nexts) > 1:
                continue
            turn = abs(wrap_to_pi(lanes[nid].heading_at(0.0) - end_heading))
            if best is None or turn < best[0]:
                best = (turn, (_to, nxt, nid))
        if best is None:
            break
        route.append(best[1])
        total += network.get_lane(best[1]).length
    return route


def fork_simulator(env: Any, seed: int | None) -> Any:
    """A copy of the highway-env env `env` to simulate ahead on: it shares the (immutable) road network
    and draws from a generator of its own, seeded with `seed` (0 for None), never from the simulator's."""
    sim = copy.deepcopy(env, {id(env.road.network): env.road.network})
    rng = np.random.default_rng(0 if seed is None else seed)
    sim.np_random = rng
    sim.road.np_random = rng
    return sim


class EgoModel:
    """A light copy of the ego MDPVehicle that is stepped alone on the (shared, read-only) road.

    Deep-copying the ego would copy the whole road; only the mutable state is copied here.
    """

    def __init__(self, ego: Any):
        self.v = copy.copy(ego)
        self.v.position = np.array(ego.position, dtype=float)
        self.v.route = list(ego.route) if ego.route else ego.route
        self.v.action = dict(ego.action)
        self.v.history = type(ego.history)(maxlen=1)
        self.v.log = []


def extrapolate(road: Any, v: Any, times: np.ndarray, pref_id: int | None = None,
                route: list | None = None) -> np.ndarray:
    """Predicted (x, y, heading) [S, 3] of vehicle `v` at `times` [S] (s), along its lane / route (see
    `RuleDemonstrator`; `route` instead of the vehicle's planned one); a vehicle off the road network
    goes straight on."""
    acc = float(v.action.get("acceleration", 0.0)) if isinstance(getattr(v, "action", None), dict) else 0.0
    acc = max(acc, -6.0) if acc < 0 else 0.0  # braking persists; acceleration is not assumed
    speed = max(v.speed, 0.0)
    t_stop = speed / -acc if acc < 0 else np.inf
    tt = np.minimum(times, t_stop)
    ds = speed * tt + 0.5 * acc * tt**2
    lane_index = v.lane_index
    try:
        lane = road.network.get_lane(lane_index)
        s0, lat0 = lane.local_coordinates(v.position)
        route = list(route or getattr(v, "route", None) or [lane_index])
        if route[0][:2] != lane_index[:2]:
            route = [lane_index] + route
        else:
            route[0] = lane_index
        route = extend_route(road.network, route, lane_index, s0 + float(ds[-1]) + 1.0, pref_id=pref_id)
        # Lateral offset decays toward the lane centre, as the lane-keeping controller does.
        target = getattr(v, "target_lane_index", lane_index)
        out = np.empty((len(times), 3))
        for k, d in enumerate(ds):
            lat = lat0 * math.exp(-times[k])
            pos, head = road.network.position_heading_along_route(route, s0 + d, lat, lane_index)
            out[k] = (pos[0], pos[1], head)
        if target != lane_index and target is not None and target[:2] == lane_index[:2]:
            # A lane change in progress: the vehicle moves over to the target lane in ~2 s.
            tlane = road.network.get_lane(target)
            s_t, lat_t = tlane.local_coordinates(v.position)
            for k, d in enumerate(ds):
                w = min(times[k] / 2.0, 1.0)
                pa = tlane.position(s_t + d, lat_t * (1 - w))
                out[k, :2] = (1 - w) * out[k, :2] + w * pa
        return out
    except (KeyError, IndexError, ValueError):
        h = v.heading
        dirv = np.array([math.cos(h), math.sin(h)])
        pos = v.position[None, :] + ds[:, None] * dirv[None, :]
        return np.concatenate([pos, np.full((len(times), 1), h)], axis=1)


def other_routes(road: Any, v: Any) -> list[list]:
    """The routes `v` could take from the end of its current lane other than its planned one: one per
    node the road network leads to from there (a junction's turns; lane 0 of each, as the junction lanes
    of intersection-v0 are single lanes), [current lane, next lane]; none on a plain road, and none where
    its plan ends with this lane (a vehicle leaving by an exit lane)."""
    lane_index = getattr(v, "lane_index", None)
    if lane_index is None:
        return []
    _from, to, _id = lane_index
    planned = list(getattr(v, "route", None) or [])
    planned_next = next((r[:2] for r in planned if r[0] == to), None)
    if planned_next is None:
        return []
    return [[lane_index, (to, nxt, 0)] for nxt in road.network.graph.get(to, {}) if (to, nxt) != planned_next]

"""The accelerated road: a per-frame snapshot for the neighbour search, a broad phase for collisions,
a lane table for the closest-lane search, and cached trajectory predictions for intersection rules.

`install(env)` switches the class of one env's road and road network to the subclasses below (nothing
else in the process changes). Each override keeps the stock method's result exactly:

- `Road.act` (every vehicle decides): the vehicles do not move while they decide, so their lane
  coordinates are computed once per frame and lane (vectorised, `geometry`), each lane's vehicles sorted by
  longitudinal coordinate, and `neighbour_vehicles` becomes a binary search with highway-env's tie rules
  (front: the smallest s >= the vehicle's, the last such in road order; rear: the largest s < it, the
  first such). A vehicle whose class highway-env does not define might move something in its `act`: after
  it the snapshot is dropped and rebuilt on the next query.
- `Road.step`: the stock pairwise loop calls `handle_collisions` for every pair, which returns at once when
  the centres are farther apart than `(diagonal_a + diagonal_b) / 2 + speed_a * dt`; that test is done for
  all pairs in one array operation (the same float64 norm) and only the pairs that pass it go through the
  stock `handle_collisions`, in the stock order.
- `RoadNetwork.get_closest_lane_index`: one vectorised distance per lane class instead of a Python loop
  over every lane; ties go to the first lane, as `np.argmin` does in the stock code.
- `RegulatedRoad.is_conflict_possible`: a vehicle's constant-speed prediction does not change while the
  rules are enforced (they only set target speeds), so it is computed once per vehicle instead of once per
  pair, and the spherical pre-check is one array operation.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from typing import Any

import numpy as np
from highway_env import utils
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import AggressiveVehicle, DefensiveVehicle, IDMVehicle, LinearVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, RoadObject

from envs.fast_sim import idm
from envs.fast_sim.geometry import LaneTable, kernel_for

# highway-env classes whose `act` moves nothing (checked against their source by `upstream`)
STILL_ACTORS = frozenset({Vehicle, ControlledVehicle, MDPVehicle, IDMVehicle, LinearVehicle, AggressiveVehicle,
                          DefensiveVehicle})
_STOCK_VELOCITY = (Vehicle.velocity, RoadObject.velocity)


class _LaneEntry:
    """Every road object's coordinates on one lane, and the ones on it sorted by (s, road order)."""

    __slots__ = ("s", "r", "sorted_s", "sorted_objects")

    def __init__(self, lane: Any, snapshot: "Snapshot") -> None:
        objects = snapshot.objects
        where = snapshot.table.column.get(id(lane)) if snapshot.table is not None else None
        kernel = kernel_for(lane) if where is None else None
        if where is not None:  # the network's lanes: every lane of a class in one array operation per frame
            s_all, r_all, on_all = snapshot.group_coordinates(where[0])
            column = where[1]
            s, r = s_all[:, column].tolist(), r_all[:, column].tolist()
            keep = np.flatnonzero(on_all[:, column]).tolist()
        elif kernel is not None:
            s_arr, r_arr = kernel.coordinates(snapshot.positions)
            on = kernel.on_lane(s_arr, r_arr, margin=1) & snapshot.not_landmark
            s, r = s_arr.tolist(), r_arr.tolist()
            keep = np.flatnonzero(on).tolist()
        else:  # a lane class without a kernel: its own methods, once per object and frame
            s, r, keep = [], [], []
            for i, obj in enumerate(objects):
                s_v, lat_v = lane.local_coordinates(obj.position)
                s.append(s_v)
                r.append(lat_v)
                if snapshot.not_landmark[i] and lane.on_lane(obj.position, s_v, lat_v, margin=1):
                    keep.append(i)
        self.s, self.r = s, r
        order = sorted((s[i], i) for i in keep)
        self.sorted_s = [key for key, _ in order]
        self.sorted_objects = [objects[i] for _, i in order]


class Snapshot:
    """The road objects at one instant of `Road.act` (positions, headings and speeds do not change)."""

    def __init__(self, road: Road) -> None:
        self.objects = road.vehicles + road.objects
        self.index = {id(obj): i for i, obj in enumerate(self.objects)}
        self.positions = np.array([obj.position for obj in self.objects], dtype=np.float64).reshape(-1, 2)
        self.not_landmark = np.array([not isinstance(obj, Landmark) for obj in self.objects], dtype=bool)
        self.lanes: dict[int, tuple[Any, _LaneEntry]] = {}
        self._kinematics: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        network = road.network
        self.table = network._lane_table() if isinstance(network, FastRoadNetwork) else None
        self._groups: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def group_coordinates(self, g: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, r, on-lane-and-not-a-landmark), each (objects, lanes of group g)."""
        hit = self._groups.get(g)
        if hit is None:
            kernel = self.table.groups[g][1]
            s, r = kernel.coordinates(self.positions[:, None, :])
            on = kernel.on_lane(s, r, margin=1) & self.not_landmark[:, None]
            hit = self._groups[g] = (s, r, on)
        return hit

    def entry(self, lane: Any) -> _LaneEntry:
        hit = self.lanes.get(id(lane))
        if hit is None:
            hit = self.lanes[id(lane)] = (lane, _LaneEntry(lane, self))
        return hit[1]

    def longitudinal(self, lane: Any, obj: Any) -> float:
        """lane.local_coordinates(obj.position)[0]."""
        i = self.index.get(id(obj))
        if i is None:
            return lane.local_coordinates(obj.position)[0]
        return self.entry(lane).s[i]

    def coordinates(self, lane: Any, obj: Any) -> tuple[float, float]:
        """lane.local_coordinates(obj.position)."""
        i = self.index.get(id(obj))
        if i is None:
            return lane.local_coordinates(obj.position)
        entry = self.entry(lane)
        return entry.s[i], entry.r[i]

    def neighbours(self, vehicle: Any, lane: Any) -> tuple[Any, Any]:
        """Road.neighbour_vehicles(vehicle, lane) without connected lanes."""
        entry = self.entry(lane)
        s = self.longitudinal(lane, vehicle)
        keys, objs = entry.sorted_s, entry.sorted_objects
        n = len(keys)
        front = rear = None
        k = bisect_left(keys, s)
        while k < n and front is None:  # smallest s_v >= s; among equal ones the last in road order
            end = bisect_right(keys, keys[k], k)
            for m in range(end - 1, k - 1, -1):
                if objs[m] is not vehicle:
                    front = objs[m]
                    break
            k = end
        k = bisect_left(keys, s)
        while k > 0 and rear is None:  # largest s_v < s; among equal ones the first in road order
            start = bisect_left(keys, keys[k - 1], 0, k)
            for m in range(start, k):
                if objs[m] is not vehicle:
                    rear = objs[m]
                    break
            k = start
        return front, rear

    def kinematics(self, obj: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """(direction, velocity) rows of `obj` as its stock properties give them, or None if unknown."""
        i = self.index.get(id(obj))
        if i is None or type(obj).direction is not RoadObject.direction or type(obj).velocity not in _STOCK_VELOCITY:
            return None
        if self._kinematics is None:
            headings = np.array([o.heading for o in self.objects], dtype=np.float64)
            speeds = np.array([o.speed for o in self.objects], dtype=np.float64)
            direction = np.stack([np.cos(headings), np.sin(headings)], axis=1)
            self._kinematics = (direction, speeds[:, None] * direction)
        direction, velocity = self._kinematics
        return direction[i], velocity[i]


class FastRoad(Road):
    """Overrides of `Road` (see the module docstring); a Road subclass so that in
    `FastRegulatedRoad(RegulatedRoad, FastRoad)` it comes between RegulatedRoad and Road."""

    _snapshot: Snapshot | None = None

    def act(self) -> None:
        if self.neighbour_vehicles_connected_lanes:
            return super().act()
        self._snapshot = Snapshot(self)
        try:
            for vehicle in self.vehicles:
                cls = type(vehicle)
                if "act" in vehicle.__dict__:
                    vehicle.act()
                    self._snapshot = Snapshot(self)  # it may have moved something
                elif cls is IDMVehicle:
                    idm.act(vehicle, self._snapshot)
                elif cls is MDPVehicle or cls is ControlledVehicle:
                    idm.controlled_act(vehicle, self._snapshot)
                else:
                    vehicle.act()
                    if cls not in STILL_ACTORS:
                        self._snapshot = Snapshot(self)  # it may have moved something
        finally:
            self._snapshot = None

    def neighbour_vehicles(self, vehicle: Any, lane_index: Any = None) -> tuple[Any, Any]:
        snapshot = self._snapshot
        if snapshot is None or self.neighbour_vehicles_connected_lanes:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        return snapshot.neighbours(vehicle, self.network.get_lane(lane_index))

    def step(self, dt: float) -> None:
        vehicles, objects = self.vehicles, self.objects
        if self.record_history or any((type(v) not in BATCH_STEPPERS and not _stock_stepper(type(v)))
                                      or "step" in v.__dict__ for v in vehicles):
            for vehicle in vehicles:
                vehicle.step(dt)
        else:
            step_vehicles(vehicles, self.network, dt)
        everything = vehicles + objects
        if any(type(o).handle_collisions is not RoadObject.handle_collisions
               or type(o)._is_colliding is not RoadObject._is_colliding for o in everything):
            for i, vehicle in enumerate(vehicles):  # the stock loop
                for other in vehicles[i + 1:]:
                    vehicle.handle_collisions(other, dt)
                for other in objects:
                    vehicle.handle_collisions(other, dt)
            return
        n = len(vehicles)
        if n == 0:
            return
        positions = np.array([o.position for o in everything], dtype=np.float64).reshape(-1, 2)
        diagonals = np.array([o.diagonal for o in everything], dtype=np.float64)
        speeds = np.array([v.speed for v in vehicles], dtype=np.float64)
        delta = positions[None, :, :] - positions[:n, None, :]  # [i, j] = other.position - self.position
        distance = np.sqrt(np.vecdot(delta, delta))
        reach = (diagonals[:n, None] + diagonals[None, :]) / 2 + (speeds * dt)[:, None]
        # stock order: for each vehicle i, the vehicles after it, then the objects
        candidate = ~(distance > reach) & (np.arange(n + len(objects))[None, :] > np.arange(n)[:, None])
        for i, j in zip(*np.nonzero(candidate)):
            vehicles[i].handle_collisions(everything[j], dt)


def _stock_stepper(cls: type) -> bool:
    """Does `cls` step exactly as Vehicle.step (plus IDMVehicle's timer)? Then `step_vehicles` can batch it."""
    ok = (cls.step in (Vehicle.step, IDMVehicle.step) and cls.clip_actions is Vehicle.clip_actions
          and cls.on_state_update is Vehicle.on_state_update)
    if ok:
        BATCH_STEPPERS.add(cls)
    return ok


BATCH_STEPPERS: set[type] = set()


def step_vehicles(vehicles: list, network: Any, dt: float) -> None:
    """`vehicle.step(dt)` for every vehicle (Vehicle.step / IDMVehicle.step), the maths in arrays.

    Each vehicle's step reads only its own state and the (static) road network, so doing the same
    operations for all vehicles at once gives the same values. Speeds and the impact / crash update stay
    per vehicle in Python (their types as in highway-env); positions are updated in place, as there.
    """
    steering = np.empty(len(vehicles), dtype=np.float64)
    for i, v in enumerate(vehicles):
        if isinstance(v, IDMVehicle):
            v.timer += dt
        v.clip_actions()
        steering[i] = v.action["steering"]
    headings = np.array([v.heading for v in vehicles], dtype=np.float64)
    speeds = np.array([v.speed for v in vehicles], dtype=np.float64)
    beta = np.arctan(1 / 2 * np.tan(steering))
    course = headings + beta
    displacement = speeds[:, None] * np.stack([np.cos(course), np.sin(course)], axis=1) * dt
    turn = speeds * np.sin(beta) / (np.array([v.LENGTH for v in vehicles], dtype=np.float64) / 2) * dt
    new_headings = headings + turn
    for i, v in enumerate(vehicles):
        v.position += displacement[i]
        if v.impact is not None:
            v.position += v.impact
            v.crashed = True
            v.impact = None
        v.heading = new_headings[i]
        v.speed += v.action["acceleration"] * dt
    if type(network) is FastRoadNetwork:
        positions = np.array([v.position for v in vehicles], dtype=np.float64).reshape(-1, 2)
        indexes = network._lane_table().closest_many(positions, new_headings)
    else:
        indexes = [network.get_closest_lane_index(v.position, v.heading) for v in vehicles]
    for v, lane_index in zip(vehicles, indexes):
        v.lane_index = lane_index
        v.lane = network.get_lane(lane_index)


class FastRegulatedRoad(RegulatedRoad, FastRoad):
    """RegulatedRoad.step (priority rules) runs first, then FastRoad.step."""

    _predictions: dict[int, tuple[np.ndarray, list]] | None = None

    def enforce_road_rules(self) -> None:
        self._predictions = {}
        try:
            super().enforce_road_rules()
        finally:
            self._predictions = None

    def _prediction(self, vehicle: Any, times: np.ndarray) -> tuple[np.ndarray, list, list]:
        hit = self._predictions.get(id(vehicle)) if self._predictions is not None else None
        if hit is None:
            positions, headings = vehicle.predict_trajectory_constant_speed(times)
            hit = (np.array(positions, dtype=np.float64).reshape(-1, 2), list(positions), list(headings))
            if self._predictions is not None:
                self._predictions[id(vehicle)] = hit
        return hit

    def is_conflict_possible(self, v1: Any, v2: Any, horizon: int = 3, step: float = 0.25) -> bool:
        times = np.arange(step, horizon, step)
        p1, positions_1, headings_1 = self._prediction(v1, times)
        p2, positions_2, headings_2 = self._prediction(v2, times)
        steps = min(len(p1), len(p2))
        gap = p2[:steps] - p1[:steps]
        close = np.flatnonzero(~(np.sqrt(np.vecdot(gap, gap)) > v1.LENGTH))
        for k in close.tolist():
            if utils.rotated_rectangles_intersect(
                (positions_1[k], 1.5 * v1.LENGTH, 0.9 * v1.WIDTH, headings_1[k]),
                (positions_2[k], 1.5 * v2.LENGTH, 0.9 * v2.WIDTH, headings_2[k]),
            ):
                return True
        return False


class FastRoadNetwork(RoadNetwork):
    """get_closest_lane_index through a `LaneTable`, rebuilt when lanes are added (add_lane) or the graph
    is replaced (highway-env's envs build their network before `install` and never change it after)."""

    def add_lane(self, _from: str, _to: str, lane: Any) -> None:
        self.__dict__.pop("_fast_table", None)
        super().add_lane(_from, _to, lane)

    def _lane_table(self) -> LaneTable:
        signature = (id(self.graph), len(self.graph))
        table = self.__dict__.get("_fast_table")
        if table is None or self.__dict__.get("_fast_signature") != signature:
            indexes, lanes = [], []
            for _from, to_dict in self.graph.items():
                for _to, road_lanes in to_dict.items():
                    for _id, lane in enumerate(road_lanes):
                        indexes.append((_from, _to, _id))
                        lanes.append(lane)
            table = self.__dict__["_fast_table"] = LaneTable(indexes, lanes)
            self.__dict__["_fast_signature"] = signature
        return table

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> tuple:
        return self._lane_table().closest(position, heading)


ROAD_CLASSES = {Road: FastRoad, RegulatedRoad: FastRegulatedRoad}


def install(env: Any) -> None:
    """Switch `env.road` and its network to the accelerated classes (exact stock classes only)."""
    road = getattr(env, "road", None)
    if road is None:
        return
    fast = ROAD_CLASSES.get(type(road))
    if fast is not None:
        road.__class__ = fast
    if type(road.network) is RoadNetwork:
        road.network.__class__ = FastRoadNetwork

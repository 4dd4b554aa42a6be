"""Vectorised lane coordinates, bit-identical to highway-env's scalar lane methods.

One `LaneKernel` holds the parameters of lanes of one class as arrays (one row per lane) and computes
`local_coordinates`, `heading_at`, `on_lane` and `distance_with_heading` for many (lane, point) pairs at
once, with numpy's broadcasting: one point on many lanes (the closest-lane search) or many points on one
lane (the neighbour search).

Why the results are the same bits as the scalar methods: every operation is the one highway-env does, in
the same order, on the same float64 values. The two that are not plain IEEE arithmetic were checked:
`np.dot` of two 2-vectors goes through BLAS (which may fuse multiply-adds), and `np.vecdot` uses the same
dot routine per row, so `np.vecdot(delta, direction)` equals `np.dot(delta, direction)` row by row
(`np.linalg.norm` of a 2-vector is `sqrt(dot(x, x))`); numpy's transcendental ufuncs (`arctan2`,
`arctan`, `sin`, `cos`) give the same result for an element whether called on a scalar or on an array.
`envs.fast_sim.upstream.check_numerics` re-checks both at start-up. Python's `math` module would *not* be
identical (different libm paths, no fused multiply-add), which is why the plain-float code elsewhere
keeps numpy for those functions.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
from highway_env.road.lane import CircularLane, SineLane, StraightLane

_PI = np.pi
_TWO_PI = 2 * np.pi


def wrap_to_pi(x: Any) -> Any:
    """highway_env.utils.wrap_to_pi, on arrays."""
    return ((x + _PI) % _TWO_PI) - _PI


class LaneKernel:
    """Parameters of lanes of one exact class, one row per lane: `FIELDS` maps a kernel array to the lane
    attribute it is read from."""

    FIELDS: dict[str, str] = {"length": "length", "width": "width", "vehicle_length": "VEHICLE_LENGTH"}

    def __init__(self, lanes: list[Any]) -> None:
        self.lanes = lanes
        for name, attribute in self.FIELDS.items():
            setattr(self, name, np.array([getattr(lane, attribute) for lane in lanes], dtype=np.float64))
        self.half_width = self.width / 2

    def coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        raise NotImplementedError

    def heading_at(self, s: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_lane(self, s: np.ndarray, r: np.ndarray, margin: float) -> np.ndarray:
        """AbstractLane.on_lane with known coordinates (width_at is constant for these classes)."""
        return (np.abs(r) <= self.half_width + margin) & (-self.vehicle_length <= s) & (s < self.length + self.vehicle_length)

    def distance_with_heading(self, point: np.ndarray, heading: float | None) -> np.ndarray:
        """AbstractLane.distance_with_heading (heading_weight 1), or .distance when heading is None."""
        s, r = self.coordinates(point)
        d = np.abs(r) + np.maximum(s - self.length, 0) + np.maximum(0 - s, 0)
        if heading is None:
            return d
        return d + 1.0 * np.abs(wrap_to_pi(heading - self.heading_at(s)))


class StraightKernel(LaneKernel):
    FIELDS = {**LaneKernel.FIELDS, "start": "start", "direction": "direction", "lateral": "direction_lateral",
              "heading": "heading"}

    def coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        delta = points - self.start
        return np.vecdot(delta, self.direction), np.vecdot(delta, self.lateral)

    def heading_at(self, s: np.ndarray) -> np.ndarray:
        return self.heading  # (broadcasts against s where it is used)


class SineKernel(StraightKernel):
    FIELDS = {**StraightKernel.FIELDS, "amplitude": "amplitude", "pulsation": "pulsation", "phase": "phase"}

    def coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, r = super().coordinates(points)
        return s, r - self.amplitude * np.sin(self.pulsation * s + self.phase)

    def heading_at(self, s: np.ndarray) -> np.ndarray:
        return self.heading + np.arctan(self.amplitude * self.pulsation * np.cos(self.pulsation * s + self.phase))


class CircularKernel(LaneKernel):
    # sense: CircularLane.direction, +1 clockwise, -1 counter-clockwise
    FIELDS = {**LaneKernel.FIELDS, "center": "center", "radius": "radius", "start_phase": "start_phase",
              "sense": "direction"}

    def coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        delta = points - self.center
        phi = np.arctan2(delta[..., 1], delta[..., 0])
        phi = self.start_phase + wrap_to_pi(phi - self.start_phase)
        r = np.sqrt(np.vecdot(delta, delta))
        return self.sense * (phi - self.start_phase) * self.radius, self.sense * (self.radius - r)

    def heading_at(self, s: np.ndarray) -> np.ndarray:
        phi = self.sense * s / self.radius + self.start_phase
        return phi + _PI / 2 * self.sense


# exact classes only: a subclass may override any of the methods these kernels reproduce
KERNELS: dict[type, type[LaneKernel]] = {StraightLane: StraightKernel, SineLane: SineKernel, CircularLane: CircularKernel}


_ONE_LANE: "weakref.WeakKeyDictionary[Any, LaneKernel | None]" = weakref.WeakKeyDictionary()


def kernel_for(lane: Any) -> LaneKernel | None:
    """The one-lane kernel of `lane` (built once per lane object), or None for a lane class without one
    (its own methods are used). Lanes do not change after their road network is built."""
    try:
        return _ONE_LANE[lane]
    except KeyError:
        kind = KERNELS.get(type(lane))
        kernel = _ONE_LANE[lane] = kind([lane]) if kind is not None else None
        return kernel


class LaneTable:
    """All lanes of a road network in `RoadNetwork.get_closest_lane_index` order, grouped by class."""

    def __init__(self, indexes: list[tuple], lanes: list[Any]) -> None:
        self.indexes = indexes
        self.count = len(lanes)
        groups: dict[type, list[int]] = {}
        self.others: list[int] = []
        for k, lane in enumerate(lanes):
            if type(lane) in KERNELS:
                groups.setdefault(type(lane), []).append(k)
            else:
                self.others.append(k)
        self.groups = [(np.array(ks), KERNELS[cls]([lanes[k] for k in ks])) for cls, ks in groups.items()]
        self.lanes = lanes
        # lane object -> (group, column in that group's kernel)
        self.column = {id(lanes[k]): (g, c) for g, (ks, _) in enumerate(self.groups) for c, k in enumerate(ks.tolist())}

    def closest(self, position: np.ndarray, heading: float | None) -> tuple:
        """RoadNetwork.get_closest_lane_index(position, heading)."""
        distances = np.empty(self.count, dtype=np.float64)
        for ks, kernel in self.groups:
            distances[ks] = kernel.distance_with_heading(position, heading)
        for k in self.others:
            distances[k] = self.lanes[k].distance_with_heading(position, heading)
        return self.indexes[int(np.argmin(distances))]

    def closest_many(self, positions: np.ndarray, headings: np.ndarray) -> list[tuple]:
        """`closest` of each row of positions (N, 2) with its heading (N,): one (N, lanes) array per class."""
        distances = np.empty((len(positions), self.count), dtype=np.float64)
        points, column = positions[:, None, :], headings[:, None]
        for ks, kernel in self.groups:
            distances[:, ks] = kernel.distance_with_heading(points, column)
        for k in self.others:
            lane = self.lanes[k]
            distances[:, k] = [lane.distance_with_heading(p, h) for p, h in zip(positions, headings.tolist())]
        return [self.indexes[k] for k in np.argmin(distances, axis=1).tolist()]

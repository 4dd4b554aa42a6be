"""IDMVehicle's decision (IDM longitudinal, MOBIL lateral, the lane-following controller) in plain floats.

The same formulas as highway-env's `IDMVehicle.act`, `change_lane_policy`, `mobil`, `acceleration`,
`desired_gap` and `ControlledVehicle.steering_control`, in the same order, with three changes that keep
every result's bits:
- `np.clip(x, a, b)` on a scalar is `min(max(x, a), b)` (the clip ufunc's own definition; 5 us -> 0.1 us),
  re-wrapped in `np.float64` where highway-env stores the clipped value;
- lane coordinates, directions and velocities come from the frame's `Snapshot` (computed once per frame,
  the same float64 values);
- `np.sqrt` of a Python float is `math.sqrt` (both IEEE correctly rounded).
What stays numpy on purpose: `np.power`, `np.arcsin`, `np.arctan`, `np.tan` and `np.dot`, whose results differ
from Python's `**` / `math` / `a*b + c*d` in the last bit on this stack (numpy's SIMD paths, BLAS's fused
multiply-add).
Only vehicles whose class is exactly `IDMVehicle` come to `act`, exactly `ControlledVehicle` or `MDPVehicle` (the
ego) to `controlled_act` (`road.FastRoad.act`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from highway_env import utils
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle

_arcsin, _arctan, _tan, _power, _dot, _float64 = np.arcsin, np.arctan, np.tan, np.power, np.dot, np.float64
_QUARTER_PI = np.pi / 4


def _clip(x: Any, low: Any, high: Any) -> Any:
    return min(max(x, low), high)


def act(self: Any, snap: Any) -> None:
    """IDMVehicle.act(self) with the frame snapshot `snap`."""
    if self.crashed:
        return
    action = {}
    self.follow_road()
    if self.enable_lane_change:
        change_lane_policy(self, snap)
    steering = steering_control(self, self.target_lane_index, snap)
    action["steering"] = _float64(_clip(steering, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
    road = self.road
    front_vehicle, _ = road.neighbour_vehicles(self, self.lane_index)
    action["acceleration"] = acceleration(self, self, front_vehicle, snap)
    if self.lane_index != self.target_lane_index:
        front_vehicle, _ = road.neighbour_vehicles(self, self.target_lane_index)
        target_idm_acceleration = acceleration(self, self, front_vehicle, snap)
        action["acceleration"] = min(action["acceleration"], target_idm_acceleration)
    action["acceleration"] = _float64(_clip(action["acceleration"], -self.ACC_MAX, self.ACC_MAX))
    Vehicle.act(self, action)


def controlled_act(self: Any, snap: Any) -> None:
    """ControlledVehicle.act(self) / MDPVehicle.act(self) without a high-level action (as Road.act calls them)."""
    self.follow_road()
    action = {
        "steering": steering_control(self, self.target_lane_index, snap),
        "acceleration": self.speed_control(self.target_speed),
    }
    action["steering"] = _float64(_clip(action["steering"], -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
    Vehicle.act(self, action)


def steering_control(self: Any, target_lane_index: Any, snap: Any) -> float:
    """ControlledVehicle.steering_control."""
    target_lane = self.road.network.get_lane(target_lane_index)
    lane_coords = snap.coordinates(target_lane, self)
    lane_next_coords = lane_coords[0] + self.speed * self.TAU_PURSUIT
    lane_future_heading = target_lane.heading_at(lane_next_coords)
    lateral_speed_command = -self.KP_LATERAL * lane_coords[1]
    heading_command = _arcsin(_clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
    heading_ref = lane_future_heading + _clip(heading_command, -_QUARTER_PI, _QUARTER_PI)
    heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
    slip_angle = _arcsin(_clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
    steering_angle = _arctan(2 * _tan(slip_angle))
    return float(_clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))


def lane_distance(ego: Any, other: Any, snap: Any) -> float:
    """ego.lane_distance_to(other) (other not None)."""
    lane = ego.lane
    assert lane is not None
    return snap.longitudinal(lane, other) - snap.longitudinal(lane, ego)


def acceleration(self: Any, ego_vehicle: Any, front_vehicle: Any, snap: Any) -> Any:
    """IDMVehicle.acceleration (self's parameters, ego_vehicle's state)."""
    if not ego_vehicle or not isinstance(ego_vehicle, Vehicle):
        return 0
    ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
    if ego_vehicle.lane and ego_vehicle.lane.speed_limit is not None:
        ego_target_speed = _clip(ego_target_speed, 0, ego_vehicle.lane.speed_limit)
    accel = self.COMFORT_ACC_MAX * (
        1 - _power(max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)), self.DELTA)
    )
    if front_vehicle:
        d = lane_distance(ego_vehicle, front_vehicle, snap)
        accel -= self.COMFORT_ACC_MAX * _power(desired_gap(self, ego_vehicle, front_vehicle, snap) / utils.not_zero(d), 2)
    return accel


def desired_gap(self: Any, ego_vehicle: Any, front_vehicle: Any, snap: Any) -> float:
    """IDMVehicle.desired_gap (projected)."""
    ab = -self.COMFORT_ACC_MAX * self.COMFORT_ACC_MIN
    ego_kin, front_kin = snap.kinematics(ego_vehicle), snap.kinematics(front_vehicle)
    if ego_kin is not None and front_kin is not None:
        dv = _dot(ego_kin[1] - front_kin[1], ego_kin[0])
    else:
        dv = _dot(ego_vehicle.velocity - front_vehicle.velocity, ego_vehicle.direction)
    return self.DISTANCE_WANTED + ego_vehicle.speed * self.TIME_WANTED + ego_vehicle.speed * dv / (2 * math.sqrt(ab))


def change_lane_policy(self: Any, snap: Any) -> None:
    """IDMVehicle.change_lane_policy."""
    if self.lane_index != self.target_lane_index:
        if self.lane_index[:2] == self.target_lane_index[:2]:
            for v in self.road.vehicles:
                if (
                    v is not self
                    and v.lane_index != self.target_lane_index
                    and isinstance(v, ControlledVehicle)
                    and v.target_lane_index == self.target_lane_index
                ):
                    d = lane_distance(self, v, snap)
                    d_star = desired_gap(self, self, v, snap)
                    if 0 < d < d_star:
                        self.target_lane_index = self.lane_index
                        break
        return
    if not utils.do_every(self.LANE_CHANGE_DELAY, self.timer):
        return
    self.timer = 0
    network = self.road.network
    for lane_index in network.side_lanes(self.lane_index):
        if not network.get_lane(lane_index).is_reachable_from(self.position):
            continue
        if abs(self.speed) < 1:
            continue
        if mobil(self, lane_index, snap):
            self.target_lane_index = lane_index


def mobil(self: Any, lane_index: Any, snap: Any) -> bool:
    """IDMVehicle.mobil."""
    road = self.road
    new_preceding, new_following = road.neighbour_vehicles(self, lane_index)
    new_following_a = acceleration(self, new_following, new_preceding, snap)
    new_following_pred_a = acceleration(self, new_following, self, snap)
    if new_following_pred_a < -self.LANE_CHANGE_MAX_BRAKING_IMPOSED:
        return False
    old_preceding, old_following = road.neighbour_vehicles(self)
    self_pred_a = acceleration(self, self, new_preceding, snap)
    if self.route and self.route[0][2] is not None:
        if np.sign(lane_index[2] - self.target_lane_index[2]) != np.sign(self.route[0][2] - self.target_lane_index[2]):
            return False
        elif self_pred_a < -self.LANE_CHANGE_MAX_BRAKING_IMPOSED:
            return False
    else:
        self_a = acceleration(self, self, old_preceding, snap)
        old_following_a = acceleration(self, old_following, self, snap)
        old_following_pred_a = acceleration(self, old_following, old_preceding, snap)
        jerk = (
            self_pred_a
            - self_a
            + self.POLITENESS * (new_following_pred_a - new_following_a + old_following_pred_a - old_following_a)
        )
        if jerk < self.LANE_CHANGE_MIN_ACC_GAIN:
            return False
    return True

"""The other vehicles' turn intent: what a turn indicator would tell (`ObservationConfig.agent_intent`).

highway-env's vehicles drive planned routes (intersection-v0 and roundabout-v0 draw a destination for
each), and a driver who knows them predicts crossings a driver who only sees positions and velocities
cannot (results/intersection_hold_speed: with every other vehicle's destination redrawn, 54 % of the rule
driver's yielding decisions in intersection change). Real drivers see part of it: the turn indicator.
This is that signal, one of three values per vehicle:

    left / straight / right = the sign of the heading change along the vehicle's planned path from where
    it is to INTENT_HORIZON m ahead (its current lane, then the lanes of its route), |change| < 30° is
    straight; the driver's left is a decreasing world heading (highway-env draws y downwards).

A vehicle with no route beyond its lane signals what its lane does (a junction lane's turn, else
straight). The horizon is fixed, not a config field, so that the observation of a dataset or a
checkpoint is known from its shapes alone (`ObservationConfig.from_shapes`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["INTENT_HORIZON", "INTENT_THRESHOLD", "INTENT_LEFT", "INTENT_STRAIGHT", "INTENT_RIGHT", "turn_intent",
           "intent_one_hots"]

INTENT_HORIZON = 50.0  # [m] along the planned path
INTENT_THRESHOLD = math.pi / 6  # [rad] a smaller heading change is "straight"
INTENT_LEFT, INTENT_STRAIGHT, INTENT_RIGHT = range(3)


def _lane(network: Any, index: tuple, current_id: int) -> Any | None:
    # a route entry may leave the lane id open (None): the same id as now where the edge has it, else lane 0
    _from, _to, lane_id = index
    lanes = network.graph.get(_from, {}).get(_to)
    if not lanes:
        return None
    if lane_id is None:
        lane_id = current_id if current_id < len(lanes) else 0
    return lanes[lane_id] if 0 <= lane_id < len(lanes) else None


def turn_intent(vehicle: Any, network: Any, horizon: float = INTENT_HORIZON) -> int:
    """INTENT_LEFT, INTENT_STRAIGHT or INTENT_RIGHT for `vehicle` on the road `network` (module docstring)."""
    lane, lane_index = vehicle.lane, vehicle.lane_index
    s = float(lane.local_coordinates(vehicle.position)[0])
    s = min(max(s, 0.0), float(lane.length))
    start = float(lane.heading_at(s))
    remaining = horizon - (float(lane.length) - s)
    if remaining <= 0:
        end = float(lane.heading_at(s + horizon))
    else:
        end = float(lane.heading_at(lane.length))
        node, current_id = lane_index[1], lane_index[2]
        for index in list(getattr(vehicle, "route", None) or []):
            if index[0] != node:  # the entries before (and including) the current lane
                continue
            nxt = _lane(network, index, current_id)
            if nxt is None:
                break
            if remaining <= nxt.length:
                end = float(nxt.heading_at(remaining))
                break
            remaining -= float(nxt.length)
            end = float(nxt.heading_at(nxt.length))
            node = index[1]
    change = (end - start + math.pi) % (2 * math.pi) - math.pi
    if change < -INTENT_THRESHOLD:
        return INTENT_LEFT
    if change > INTENT_THRESHOLD:
        return INTENT_RIGHT
    return INTENT_STRAIGHT


def intent_one_hots(vehicles: list[Any], network: Any) -> np.ndarray:
    """[N, 3] one-hot intents (left, straight, right) of `vehicles` (all of them: any can be one of the K
    nearest, now or in a later frame's history)."""
    out = np.zeros((len(vehicles), 3))
    for row, v in enumerate(vehicles):
        out[row, turn_intent(v, network)] = 1.0
    return out

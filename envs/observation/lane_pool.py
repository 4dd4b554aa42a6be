"""The per-process pool of lane caches: every road of the same geometry shares one `LaneCache`."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

from highway_env.road.lane import CircularLane, SineLane, StraightLane

from envs.observation.lanes import LaneCache, network_lanes


def lane_geometry(lane: Any) -> tuple | None:
    """Everything `LaneCache` reads from `lane` (centre-line, width, length) as a hashable key, or None for
    a lane type whose geometry is not keyed here (its cache is then never shared)."""
    kind = type(lane)
    if kind is StraightLane:
        return ("straight", *map(float, lane.start), *map(float, lane.end), float(lane.width))
    if kind is SineLane:
        return ("sine", *map(float, lane.start), *map(float, lane.end), float(lane.width),
                float(lane.amplitude), float(lane.pulsation), float(lane.phase))
    if kind is CircularLane:
        return ("circular", *map(float, lane.center), float(lane.radius), float(lane.start_phase),
                float(lane.end_phase), float(lane.direction), float(lane.width))
    return None


_SHARED_LANE_CACHES: "OrderedDict[tuple, LaneCache]" = OrderedDict()
SHARED_LANE_CACHES_MAX = 8  # road geometries kept per process (least recently used dropped first)


def lane_cache_for(network: Any, spacing: float, tile_size: float) -> LaneCache:
    """The `LaneCache` of `network`, shared by every road of the same geometry in this process.

    highway-env builds a new but identical road at every reset, and sampling it is the dominant cost of a
    reset (a 4-lane highway: ~6 ms, more than a policy step costs); envs of one process (a SerialEnv worker)
    share it too. The key is every lane's graph position and exact geometry, so two roads share a cache only
    if `LaneCache` would compute the same arrays for both; a lane type without a geometry key disables sharing.
    A cache is read-only after construction apart from its block memo, itself a function of the geometry.
    """
    parts = []
    for _from, _to, lane_id, lane in network_lanes(network):
        geometry = lane_geometry(lane)
        if geometry is None:
            return LaneCache(network, spacing, tile_size)
        parts.append((_from, _to, lane_id, geometry))
    key = (float(spacing), float(tile_size), tuple(parts))
    cache = _SHARED_LANE_CACHES.get(key)
    if cache is None:
        cache = _SHARED_LANE_CACHES[key] = LaneCache(network, spacing, tile_size)
        while len(_SHARED_LANE_CACHES) > SHARED_LANE_CACHES_MAX:
            _SHARED_LANE_CACHES.popitem(last=False)
    else:
        _SHARED_LANE_CACHES.move_to_end(key)
    return cache

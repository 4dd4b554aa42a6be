"""What the accelerated step assumes about highway-env and numpy, checked before an env is accelerated.

highway-env: the SHA-256 of the source (`inspect.getsource`) of every function the fast path reproduces or
relies on. A highway-env whose sources all match is accepted whatever its version string (the code is the
same); any difference is refused with `UnsupportedHighwayEnv`, naming the functions that changed, instead of
silently simulating something else. To support a new release: read the changed functions, port the
change to `envs/fast_sim/`, run tests/test_fast_sim.py, then add its hashes (`python -m envs.fast_sim.upstream`
prints them).

numpy: the identities the vectorised code rests on (`np.vecdot` row-wise equals `np.dot` of 2-vectors,
`np.linalg.norm` equals `sqrt(vecdot)`, array ufuncs equal their scalar calls) are tested on random data.
"""

from __future__ import annotations

import hashlib
import inspect
import sys
from typing import Any

import highway_env
import numpy as np
from highway_env import utils
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.lane import AbstractLane, CircularLane, SineLane, StraightLane
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle, LinearVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject

from expertad.errors import InputError


class UnsupportedHighwayEnv(InputError):
    """The installed highway-env (or numpy) is not one the accelerated step reproduces exactly."""


def _functions() -> dict[str, Any]:
    """Every upstream function whose behaviour the fast path reproduces or relies on."""
    out: dict[str, Any] = {}
    for cls, names in (
        (AbstractEnv, ["_simulate"]),
        (Road, ["act", "step", "neighbour_vehicles"]),
        (RegulatedRoad, ["step", "enforce_road_rules", "is_conflict_possible"]),
        (RoadNetwork, ["get_closest_lane_index", "get_lane", "side_lanes"]),
        (AbstractLane, ["on_lane", "is_reachable_from", "distance", "distance_with_heading", "local_angle"]),
        (StraightLane, ["__init__", "local_coordinates", "heading_at", "width_at"]),
        (SineLane, ["__init__", "local_coordinates", "heading_at"]),
        (CircularLane, ["__init__", "local_coordinates", "heading_at", "width_at"]),
        (RoadObject, ["__init__", "handle_collisions", "_is_colliding", "lane_distance_to", "direction", "velocity"]),
        (Vehicle, ["act", "step", "velocity"]),
        (ControlledVehicle, ["act", "steering_control", "speed_control", "follow_road",
                             "predict_trajectory_constant_speed"]),
        (MDPVehicle, ["act"]),
        (IDMVehicle, ["act", "step", "acceleration", "desired_gap", "change_lane_policy", "mobil"]),
        (LinearVehicle, ["act"]),
    ):
        for name in names:
            attr = inspect.getattr_static(cls, name)
            out[f"{cls.__name__}.{name}"] = attr.fget if isinstance(attr, property) else getattr(attr, "__func__", attr)
    for name in ("wrap_to_pi", "not_zero", "do_every", "rotated_rectangles_intersect"):
        out[f"utils.{name}"] = getattr(utils, name)
    return out


def source_hashes() -> dict[str, str]:
    return {name: hashlib.sha256(inspect.getsource(fn).encode()).hexdigest()[:16] for name, fn in _functions().items()}


# highway-env releases whose sources the fast path reproduces: {version: {function: sha256[:16]}}
KNOWN: dict[str, dict[str, str]] = {
    "1.12.2": {
        "AbstractEnv._simulate": "b02e8250d76fda79",
        "Road.act": "ce0167736a7ff43f",
        "Road.step": "f8751851df05287f",
        "Road.neighbour_vehicles": "6401966dd2bc7350",
        "RegulatedRoad.step": "44951c619af6090e",
        "RegulatedRoad.enforce_road_rules": "5400868611449615",
        "RegulatedRoad.is_conflict_possible": "e1afba96e3f9b2cf",
        "RoadNetwork.get_closest_lane_index": "c096c36847553fd0",
        "RoadNetwork.get_lane": "c5ab3a9028b9d5d4",
        "RoadNetwork.side_lanes": "aca319c3ce6dd489",
        "AbstractLane.on_lane": "737440dd0b30c7fd",
        "AbstractLane.is_reachable_from": "75ae04d01e5a7427",
        "AbstractLane.distance": "f37fb4049555305f",
        "AbstractLane.distance_with_heading": "d3bfb2b18b4589ad",
        "AbstractLane.local_angle": "7b7f68bcde031101",
        "StraightLane.__init__": "3ba0b4f059ee0c45",
        "StraightLane.local_coordinates": "cc85099a835712ba",
        "StraightLane.heading_at": "40d21b3b5c900fc8",
        "StraightLane.width_at": "a3f9e9578226633b",
        "SineLane.__init__": "68fcce7b4df1da42",
        "SineLane.local_coordinates": "235d405048854765",
        "SineLane.heading_at": "97a0a1c128de40a7",
        "CircularLane.__init__": "5c9e2d561b2e1429",
        "CircularLane.local_coordinates": "e4af601b09c668fd",
        "CircularLane.heading_at": "5d696b860219de4e",
        "CircularLane.width_at": "a3f9e9578226633b",
        "RoadObject.__init__": "ad936e91055bc7cf",
        "RoadObject.handle_collisions": "22d09daae961356d",
        "RoadObject._is_colliding": "0855e4f7e45cfac5",
        "RoadObject.lane_distance_to": "af1d4b4457a7ece1",
        "RoadObject.direction": "a4c77726611faa88",
        "RoadObject.velocity": "4adf0dc72944ece9",
        "Vehicle.act": "fdb4fe0b64f7e4eb",
        "Vehicle.step": "da2898cee3d632de",
        "Vehicle.velocity": "8306b4e7bb130034",
        "ControlledVehicle.act": "0112c74c240362c5",
        "ControlledVehicle.steering_control": "43c0c692d1dee36c",
        "ControlledVehicle.speed_control": "7f396ad3b09632bd",
        "ControlledVehicle.follow_road": "64dcd58fe8bf5f73",
        "ControlledVehicle.predict_trajectory_constant_speed": "4039d47111fcc524",
        "MDPVehicle.act": "8641588076a2069d",
        "IDMVehicle.act": "c0f254a624d328a2",
        "IDMVehicle.step": "0a9d69d92d9e714f",
        "IDMVehicle.acceleration": "39b9ba61a36409b0",
        "IDMVehicle.desired_gap": "fe6699a416db83f2",
        "IDMVehicle.change_lane_policy": "fd17bcecf4e9a6d3",
        "IDMVehicle.mobil": "b5735ff10b6cde58",
        "LinearVehicle.act": "28ba09f1ad90e390",
        "utils.wrap_to_pi": "603d745ca127a314",
        "utils.not_zero": "f9806f813c24b658",
        "utils.do_every": "6bc9a36388d1e424",
        "utils.rotated_rectangles_intersect": "2e2b315f059725d2",
    },
}


def _numerics_ok() -> str | None:
    rng = np.random.default_rng(12345)
    a = rng.normal(0.0, 300.0, (64, 2))
    b = rng.normal(0.0, 1.0, (64, 2))
    rows = np.vecdot(a, b)
    if any(rows[i] != np.dot(a[i], b[i]) for i in range(len(a))):
        return "np.vecdot differs from np.dot on 2-vectors"
    if any(np.sqrt(np.vecdot(a[i], a[i])) != np.linalg.norm(a[i]) for i in range(len(a))):
        return "np.linalg.norm differs from sqrt(vecdot)"
    x = a[:, 0] / 100.0
    for fn in (np.sin, np.cos, np.arctan, np.tan):
        if any(fn(x)[i] != fn(float(x[i])) for i in range(len(x))):
            return f"np.{fn.__name__} on an array differs from its scalar call"
    if any(np.arctan2(a[:, 1], a[:, 0])[i] != np.arctan2(a[i, 1], a[i, 0]) for i in range(len(a))):
        return "np.arctan2 on an array differs from its scalar call"
    return None


_CHECKED: list[bool] = []


def check() -> None:
    """Raise UnsupportedHighwayEnv unless the installed highway-env and numpy are ones the fast path reproduces."""
    if _CHECKED:
        return
    hashes = source_hashes()
    matches = [version for version, known in KNOWN.items() if known == hashes]
    if not matches:
        nearest = KNOWN.get(highway_env.__version__) or next(iter(KNOWN.values()))
        changed = sorted(name for name in hashes if nearest.get(name) != hashes[name])
        raise UnsupportedHighwayEnv(
            f"fast_sim does not know highway-env {highway_env.__version__} (it reproduces "
            f"{', '.join(KNOWN)}); changed: {', '.join(changed[:8])}{' ...' if len(changed) > 8 else ''}. "
            f"Use fast_sim=False (stock highway-env), or port the change (envs/fast_sim/upstream.py)"
        )
    problem = _numerics_ok()
    if problem is not None:
        raise UnsupportedHighwayEnv(f"fast_sim: {problem} with numpy {np.__version__}; use fast_sim=False")
    _CHECKED.append(True)


if __name__ == "__main__":  # print the hashes of the installed release, for KNOWN
    for name, digest in source_hashes().items():
        sys.stdout.write(f'        "{name}": "{digest}",\n')
